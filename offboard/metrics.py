"""The summary metrics of a run, accumulated chunk by chunk (a flight of any length in flat memory).

:class:`RunningMetrics` takes the full-rate histories in chunks (:meth:`~RunningMetrics.fold`) and keeps only sums,
counts, extremes and the first and last values, so a recorder can forget each chunk once it is folded. Folding a
whole run as one chunk (the offline loop) gives exactly what the arrays give at once (the same numpy reductions on
the same arrays); folding it in chunks gives the same up to the rounding of adding partial sums. The one exception
is the step time's median and 99th percentile: exact when the run was folded as one chunk, otherwise read from a
histogram of 1 % wide bins (the step time is a diagnostic of the machine, not of the controller).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["RunningMetrics", "SUMMARY_WINDOWS"]

# metric windows (s), as in the issue: tracking before the jump, after it has settled, attitude overall
SUMMARY_WINDOWS = {"position": ((10.0, 30.0), (40.0, 60.0)), "attitude": ((10.0, 60.0),)}

# step-time histogram: log-spaced bins from 10 ns to 100 s, 1 % wide
_HIST_EDGES_NS = np.geomspace(10.0, 1e11, int(np.ceil(np.log(1e10) / np.log(1.01))) + 1)


class _Window:
    """Sums of squares over one time window: the error norm and each axis."""

    def __init__(self, lo: float, hi: float):
        self.lo, self.hi = lo, hi
        self.count = 0
        self.sum_norm = 0.0
        self.sum_axes = np.zeros(3)

    def fold(self, t: np.ndarray, norm: np.ndarray, err: np.ndarray) -> None:
        mask = (t >= self.lo) & (t < self.hi)
        k = int(np.count_nonzero(mask))
        if k == 0:
            return
        self.count += k
        self.sum_norm += float(np.sum(norm[mask] ** 2))
        self.sum_axes += [float(np.sum(np.abs(err[mask, i]) ** 2)) for i in range(3)]

    def rms(self) -> float | None:
        return float(np.sqrt(self.sum_norm / self.count)) if self.count else None

    def rms_axes(self) -> list:
        return [float(np.sqrt(v / self.count)) if self.count else None for v in self.sum_axes]

    @property
    def label(self) -> str:
        return f"{self.lo:g}-{self.hi:g}"


def _nanmax(a, b):
    """max that keeps NaN (as ndarray.max does), of possibly None values."""
    if a is None:
        return b
    if b is None:
        return a
    return float(np.maximum(a, b))


class RunningMetrics:
    """Everything ``summary.json`` derives from the full-rate histories (see :func:`offboard.runlog.summarize`).

    ``jump_s``: the disturbance jump (the "after_30" maximum); ``lost_threshold_m``, ``settle_s``,
    ``tracked_max_error_m`` (None: the lost threshold), ``startup_lost_m`` (the start-up's bound, inf: none): the
    tracking rule (:func:`offboard.runlog.tracking_outcome`)."""

    def __init__(self, jump_s: float, lost_threshold_m: float, settle_s: float,
                 tracked_max_error_m: float | None = None, startup_lost_m: float = math.inf):
        self.jump_s, self.lost_threshold_m, self.settle_s = jump_s, lost_threshold_m, settle_s
        self.startup_lost_m = startup_lost_m
        self.tracked_max_error_m = lost_threshold_m if tracked_max_error_m is None else tracked_max_error_m
        self.n = 0
        self.position = [_Window(lo, hi) for lo, hi in SUMMARY_WINDOWS["position"]]
        self.attitude = [_Window(lo, hi) for lo, hi in SUMMARY_WINDOWS["attitude"]]
        self.max_after_jump = None
        self.max_overall = None
        self.judged = False  # a step after the settle time was recorded
        self.lost_at_s = None
        self.max_after_settle = None  # largest finite error after the settle time
        self.final = None  # (time, position error, attitude error) of the last step
        self.sat_any = 0
        self.sat_channels = np.zeros(4, dtype=np.int64)
        self.neurons_first = None
        self.neurons_min = self.neurons_max = self.neurons_last = None
        self.step_hist = np.zeros(len(_HIST_EDGES_NS) + 1, dtype=np.int64)
        self.step_max_ns = None
        self.folds = 0
        self._step_exact = None  # the step times of a single fold

    def fold(self, t, e_pos, e_att, sat, neurons, step_ns) -> None:
        """One chunk of full-rate history (arrays of the same length, in recording order)."""
        n = len(t)
        if n == 0:
            return
        ep = np.linalg.norm(e_pos, axis=1)
        ea = np.linalg.norm(e_att, axis=1)
        for w in self.position:
            w.fold(t, ep, e_pos)
        for w in self.attitude:
            w.fold(t, ea, e_att)
        after = t >= self.jump_s
        if after.any():
            self.max_after_jump = _nanmax(self.max_after_jump, float(ep[after].max()))
        self.max_overall = _nanmax(self.max_overall, float(ep.max()))
        self._fold_outcome(t, ep)
        self.final = (float(t[-1]), e_pos[-1].tolist(), e_att[-1].tolist())
        self.sat_any += int(np.count_nonzero(sat.any(axis=1)))
        self.sat_channels += np.count_nonzero(sat, axis=0)
        self._fold_neurons(neurons)
        st = np.asarray(step_ns, dtype=float)
        self.step_hist += np.bincount(np.searchsorted(_HIST_EDGES_NS, st), minlength=len(self.step_hist))
        self.step_max_ns = _nanmax(self.step_max_ns, float(st.max()))
        self._step_exact = st.copy() if self.folds == 0 else None
        self.folds += 1
        self.n += n

    def _fold_outcome(self, t, ep) -> None:
        after = t >= self.settle_s
        early = ~after & ~(ep < self.startup_lost_m)  # the start-up's own bound (a NaN counts, as after it)
        if self.lost_at_s is None and early.any():
            self.lost_at_s = float(t[int(np.argmax(early))])
        if not after.any():
            return
        self.judged = True
        e, ta = ep[after], t[after]
        bad = ~(e < self.lost_threshold_m)
        if self.lost_at_s is None and bad.any():
            self.lost_at_s = float(ta[int(np.argmax(bad))])
        finite = e[np.isfinite(e)]
        if len(finite):
            self.max_after_settle = _nanmax(self.max_after_settle, float(finite.max()))

    def _fold_neurons(self, neurons) -> None:
        if self.neurons_first is None:
            self.neurons_first = [int(v) for v in neurons[0]]
            self.neurons_min, self.neurons_max = neurons.min(axis=0), neurons.max(axis=0)
        else:
            self.neurons_min = np.minimum(self.neurons_min, neurons.min(axis=0))
            self.neurons_max = np.maximum(self.neurons_max, neurons.max(axis=0))
        self.neurons_last = [int(v) for v in neurons[-1]]

    # -- reading ---------------------------------------------------------------------------------------------------
    def outcome(self, nonfinite: bool) -> dict:
        if not self.judged:
            return {"tracked": None if self.lost_at_s is None else False, "lost_at_s": self.lost_at_s,
                    "max_position_error_m": None}
        within = (self.lost_at_s is None and not nonfinite and self.max_after_settle is not None
                  and self.max_after_settle < self.tracked_max_error_m)
        return {"tracked": within, "lost_at_s": self.lost_at_s, "max_position_error_m": self.max_after_settle}

    def step_time_us(self) -> dict:
        """median, p99 and max of the step time (us): exact after one fold, else from the histogram."""
        if self.n == 0:
            return {"median": None, "p99": None, "max": None}
        if self._step_exact is not None:
            st = self._step_exact / 1e3
            return {"median": float(np.median(st)), "p99": float(np.percentile(st, 99)), "max": float(st.max())}
        return {"median": self._quantile(0.5), "p99": self._quantile(0.99), "max": self.step_max_ns / 1e3}

    def _quantile(self, q: float) -> float:
        cum = np.cumsum(self.step_hist)
        k = int(np.searchsorted(cum, q * cum[-1]))
        edges = _HIST_EDGES_NS
        lo = edges[k - 1] if k >= 1 else edges[0]
        hi = edges[k] if k < len(edges) else edges[-1]
        return float(np.sqrt(lo * hi)) / 1e3

    def neurons(self, splits, prunes) -> dict:
        out = {}
        for i, key in enumerate(("position", "attitude")):
            if self.neurons_first is None:
                first = lo = hi = last = 0
            else:
                first, lo, hi, last = (self.neurons_first[i], int(self.neurons_min[i]), int(self.neurons_max[i]),
                                       self.neurons_last[i])
            out[key] = {"initial": first, "min": lo, "max": hi, "final": last, "splits": splits[i],
                        "prunes": prunes[i], "changed": bool(lo != hi)}
        return out
