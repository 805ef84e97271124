"""What a supervised run reports (summary.json's supervision keys): made by :mod:`offboard.supervisor`, kept by
:mod:`offboard.recorder`'s result. A module below both, so that the recorder need not import the supervisor."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["SupervisionReport"]


@dataclass(frozen=True)
class SupervisionReport:
    """What a supervised run adds to summary.json (``offboard.runlog``)."""

    recoveries_per_axis: tuple[int, ...]  # AXES order
    handed_over_at_s: float | None
    handover_reason: str  # "" unless handed over: "<kind>: <words>"
    # judged steps with the error on or outside (20) of the un-widened (18) (no re-open), AXES order
    violations_unwidened_per_axis: tuple[int, ...] | None = None

    @property
    def recoveries(self) -> int:
        return int(sum(self.recoveries_per_axis))
