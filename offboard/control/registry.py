"""Every controller by its CLI name: ``make_controller(name, cfg, dt_s)``."""

from __future__ import annotations

from ..config import Config
from .types import Controller

__all__ = ["CONTROLLERS", "make_controller"]

CONTROLLERS = ("ssnn-appc", "rbf", "none", "ft-do")


def make_controller(name: str, cfg: Config, dt_s: float | None = None) -> Controller:
    """Build a controller by its CLI name; ``dt_s`` is the control period (default: the scenario's dt)."""
    from .cascade import SSNNAPPC
    from .ftdo import FiniteTimeDOController

    if name in ("ssnn-appc", "rbf", "none"):
        return SSNNAPPC(cfg, {"ssnn-appc": "ssnn"}.get(name, name), dt_s)
    if name == "ft-do":
        return FiniteTimeDOController(cfg, dt_s)
    raise ValueError(f"unknown controller {name!r}; expected one of {', '.join(CONTROLLERS)}")
