"""Supervisor step-time benchmark (not a test): ``Supervisor.step`` (the compiled ``judge`` and the un-widened
count) in the closed loop of the paper scenario, median and p99 over the steps, repeated to show the noise.

Usage: python bench/bench_supervisor.py [--duration S] [--repeats N] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from offboard.config import load_config  # noqa: E402
from offboard.control.registry import make_controller  # noqa: E402
from offboard.control.types import Reference, VehicleState  # noqa: E402
from offboard.model.plant import PlantParams, QuadrotorPlant  # noqa: E402
from offboard.model.scenario import disturbance_from_config, initial_state, reference  # noqa: E402
from offboard.supervisor import make_supervisor  # noqa: E402


def supervised_loop_ns(cfg, steps: int) -> np.ndarray:
    """Fly the paper scenario with SSNN-APPC for ``steps`` steps; the supervisor's ns per step."""
    sc = cfg.scenario
    plant = QuadrotorPlant(PlantParams.from_model(cfg.plant), initial_state(sc), sc.dt_s, disturbance_from_config(cfg))
    ctrl = make_controller("ssnn-appc", cfg)
    sup = make_supervisor(cfg, ctrl)
    ref, st = Reference(), VehicleState()
    ns = np.empty(steps, dtype=np.int64)
    for k in range(steps):
        t = k * sc.dt_s
        st.set_from_vector(plant.x)
        reference(t, sc.desired_yaw_rad, ref)
        out = ctrl.update(t, st, ref)
        t0 = time.perf_counter_ns()
        h = sup.step(t, st, ref, out)
        ns[k] = time.perf_counter_ns() - t0
        assert h is None, h
        plant.step(out.thrust_N, out.torque_N_m)
    return ns


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds per repeat (1 kHz steps)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    cfg = load_config(ROOT / "configs" / "paper.toml", ["supervisor.enabled=true"])
    supervised_loop_ns(cfg, 100)  # compile (or load the cache)
    rows = []
    for r in range(a.repeats):
        ns = supervised_loop_ns(cfg, int(round(a.duration / cfg.scenario.dt_s)))
        rows.append({"repeat": r, "median_us": float(np.median(ns)) / 1e3,
                     "p99_us": float(np.percentile(ns, 99)) / 1e3})
        print(f"supervisor.step  repeat {r}: median {rows[-1]['median_us']:.2f} us  p99 {rows[-1]['p99_us']:.2f} us",
              flush=True)
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
