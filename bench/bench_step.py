"""Step-time benchmark (not a test): controller update and plant step, median and p99 over many steps.

Every figure is measured in this run, beside its baselines:
  * floor      - a controller that does nothing, called through the same loop: the cost of the call and timer;
  * ssnn-appc, rbf, none, ft-do, px4-pos - the five controllers, compiled (numba), in the closed loop of the paper
                 scenario (start-up, the t = 30 s jump and saturation included), repeated to show the noise;
  * pure-python - ssnn-appc with OFFBOARD_NO_JIT=1 (the same code, uncompiled), in a subprocess;
  * plant      - one RK4 step of eq. (1)-(4) with the disturbance (65).

Usage: python bench/bench_step.py [--duration S] [--repeats N] [--json FILE]
Target (issue 2): SSNN-APPC step <= 25 us median on this machine.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from offboard.config import load_config  # noqa: E402
from offboard.control.types import ControlOutput, Reference, VehicleState  # noqa: E402
from offboard.control.registry import make_controller  # noqa: E402
from offboard.model.plant import PlantParams, QuadrotorPlant  # noqa: E402
from offboard.model.scenario import disturbance_from_config, initial_state, reference  # noqa: E402

TARGET_US = 25.0


class NullController:
    name = "floor"

    def __init__(self, cfg):
        self.out = ControlOutput()
        self.out.thrust_N = cfg.model.mass_kg * cfg.model.gravity_m_s2

    def reset(self):
        pass

    def update(self, t, state, ref):
        return self.out


def closed_loop_times(cfg, ctrl, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Fly the paper scenario for `steps` steps; return (controller ns per step, plant ns per step)."""
    sc = cfg.scenario
    dt = sc.dt_s
    plant = QuadrotorPlant(PlantParams.from_model(cfg.plant), initial_state(sc), dt, disturbance_from_config(cfg))
    ref, st = Reference(), VehicleState()
    c_ns = np.empty(steps, dtype=np.int64)
    p_ns = np.empty(steps, dtype=np.int64)
    perf = time.perf_counter_ns
    hover = cfg.model.mass_kg * cfg.model.gravity_m_s2
    for k in range(steps):
        t = k * dt
        reference(t, sc.desired_yaw_rad, ref)
        st.set_from_vector(plant.x)
        t0 = perf()
        out = ctrl.update(t, st, ref)
        t1 = perf()
        if isinstance(ctrl, NullController):
            plant.step(hover, out.torque_N_m)
        else:
            plant.step(out.thrust_N, out.torque_N_m)
        t2 = perf()
        c_ns[k] = t1 - t0
        p_ns[k] = t2 - t1
    return c_ns, p_ns


def stats(ns: np.ndarray) -> dict:
    us = ns / 1e3
    return {"steps": int(len(us)), "median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99)),
            "mean_us": float(np.mean(us)), "max_us": float(np.max(us))}


def pure_python(steps: int, cfg_path: str) -> dict | None:
    """The same ssnn-appc code uncompiled, in a fresh interpreter (OFFBOARD_NO_JIT is read at import)."""
    code = (
        "import sys, json; sys.path.insert(0, %r); sys.path.insert(0, %r)\n"
        "from bench_step import closed_loop_times, stats\n"
        "from offboard.config import load_config\nfrom offboard.control.registry import make_controller\n"
        "cfg = load_config(%r); c, p = closed_loop_times(cfg, make_controller('ssnn-appc', cfg), %d)\n"
        "print(json.dumps({'controller': stats(c), 'plant': stats(p)}))\n"
    ) % (str(ROOT), str(ROOT / "bench"), cfg_path, steps)
    env = dict(os.environ, OFFBOARD_NO_JIT="1")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=900)
    if proc.returncode != 0:
        print(proc.stderr, file=sys.stderr)
        return None
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default=str(ROOT / "configs" / "paper.toml"))
    ap.add_argument("--duration", type=float, default=60.0, help="simulated seconds per run (default 60)")
    ap.add_argument("--repeats", type=int, default=3, help="runs of ssnn-appc, to show the noise (default 3)")
    ap.add_argument("--python-steps", type=int, default=3000, help="steps of the uncompiled baseline")
    ap.add_argument("--json", default=str(ROOT / "runs" / "bench.json"), help="where to write the figures")
    args = ap.parse_args(argv)
    cfg = load_config(args.config)
    steps = int(round(args.duration / cfg.scenario.dt_s))
    if steps < 10_000:
        print(f"warning: {steps} steps; the issue asks for at least 10,000", file=sys.stderr)
    results: dict = {"machine": {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
                                 "python": platform.python_version(), "numpy": np.__version__,
                                 "load_avg_1m": os.getloadavg()[0]},
                     "steps_per_run": steps, "target_us": TARGET_US}
    # warm-up: compile and load every kernel before timing
    for name in ("ssnn-appc", "rbf", "none", "ft-do", "px4-pos"):
        closed_loop_times(cfg, make_controller(name, cfg), 50)
    rows = []
    c, p = closed_loop_times(cfg, NullController(cfg), steps)
    results["floor"] = stats(c)
    rows.append(("floor (empty update)", stats(c)))
    plant_runs = [stats(p)]
    runs = []
    for r in range(args.repeats):
        c, p = closed_loop_times(cfg, make_controller("ssnn-appc", cfg), steps)
        runs.append(stats(c))
        plant_runs.append(stats(p))
        print(f"ssnn-appc run {r + 1}/{args.repeats}: median {runs[-1]['median_us']:.2f} us, "
              f"p99 {runs[-1]['p99_us']:.2f} us", file=sys.stderr)
    med = [x["median_us"] for x in runs]
    results["ssnn-appc"] = {"runs": runs, "median_of_medians_us": float(np.median(med)),
                            "spread_of_medians_us": [float(min(med)), float(max(med))]}
    rows.append(("ssnn-appc (compiled)", runs[int(np.argsort(med)[len(med) // 2])]))
    for name in ("rbf", "none", "ft-do", "px4-pos"):
        c, p = closed_loop_times(cfg, make_controller(name, cfg), steps)
        results[name] = stats(c)
        rows.append((f"{name} (compiled)", stats(c)))
        plant_runs.append(stats(p))
    py = pure_python(args.python_steps, args.config)
    if py is not None:
        results["pure-python"] = py
        rows.append(("ssnn-appc, OFFBOARD_NO_JIT=1", py["controller"]))
    pm = [x["median_us"] for x in plant_runs]
    results["plant"] = {"median_of_medians_us": float(np.median(pm)), "spread_of_medians_us": [min(pm), max(pm)],
                        "p99_us": float(np.median([x["p99_us"] for x in plant_runs]))}
    rows.append(("plant RK4 step (compiled)", {"steps": steps * len(plant_runs), "median_us": float(np.median(pm)),
                                               "p99_us": results["plant"]["p99_us"]}))
    if py is not None:
        rows.append(("plant RK4 step, OFFBOARD_NO_JIT=1", py["plant"]))

    print(f"\nstep times on {results['machine']['cpu']} ({results['machine']['cores']} cores), "
          f"python {results['machine']['python']}, 1-min load {results['machine']['load_avg_1m']:.2f}")
    print(f"{'what':38s} {'steps':>8s} {'median us':>10s} {'p99 us':>10s}")
    for name, s in rows:
        print(f"{name:38s} {s['steps']:8d} {s['median_us']:10.2f} {s['p99_us']:10.2f}")
    mm = results["ssnn-appc"]["median_of_medians_us"]
    lo, hi = results["ssnn-appc"]["spread_of_medians_us"]
    verdict = "meets" if mm <= TARGET_US else "MISSES"
    print(f"\nssnn-appc median {mm:.2f} us (runs {lo:.2f}-{hi:.2f}) {verdict} the {TARGET_US:.0f} us target; "
          f"{mm - results['floor']['median_us']:.2f} us above the empty-update floor")
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(results, indent=2) + "\n")
    print(f"written: {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
