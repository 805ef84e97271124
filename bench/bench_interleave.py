"""Another checkout's controllers against this one's, interleaved in one process (not a test): the per-step cost
of ``update`` (median and p99) on one replayed trajectory.

Usage: python bench/bench_interleave.py --old DIR [--config FILE] [--steps N] [--rounds R] [--controllers NAME ...]

DIR is a checkout (``git worktree add --detach DIR <commit>``); its ``offboard`` package is copied to a temporary
directory as ``offboard_old`` and imported beside this one (``offboard``). The states and references are recorded
once, from this checkout's first controller flying the config's scenario on its plant; then, round after round,
each controller of both checkouts replays them from a reset in lockstep (at every step the old one and the new one
are timed on the same state, which goes first alternating by round), so both see the same load. Each round's
median and p99 (us) are printed, then the median over the rounds and of the rounds' ratios new / old.
"""

from __future__ import annotations

import argparse
import importlib
import os
import shutil
import sys
import tempfile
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


def import_old(old: Path):
    """The other checkout's package, as ``offboard_old`` (its modules import each other relatively)."""
    tmp = Path(tempfile.mkdtemp(prefix="bench_old_"))
    shutil.copytree(old / "offboard", tmp / "offboard_old", ignore=shutil.ignore_patterns("__pycache__"))
    sys.path.insert(0, str(tmp))
    return (importlib.import_module("offboard_old.config"), importlib.import_module("offboard_old.control.registry"),
            importlib.import_module("offboard_old.control.types"))


def record(cfg, name: str, steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(times, states 12, references 11: p, v, a, yaw, yaw rate) of ``name`` flying the scenario."""
    sc = cfg.scenario
    plant = QuadrotorPlant(PlantParams.from_model(cfg.plant), initial_state(sc), sc.dt_s, disturbance_from_config(cfg))
    ctrl, ref, st = make_controller(name, cfg), Reference(), VehicleState()
    xs, rs = np.empty((steps, 12)), np.empty((steps, 11))
    for k in range(steps):
        reference(k * sc.dt_s, sc.desired_yaw_rad, ref)
        st.set_from_vector(plant.x)
        xs[k] = plant.x
        rs[k] = (*ref.position_m, *ref.velocity_m_s, *ref.acceleration_m_s2, ref.yaw_rad, ref.yaw_rate_rad_s)
        out = ctrl.update(k * sc.dt_s, st, ref)
        plant.step(out.thrust_N, out.torque_N_m)
    return np.arange(steps) * sc.dt_s, xs, rs


def replay(pair, types, ts, xs, rs, first: int) -> np.ndarray:
    """ns per ``update`` of each controller of ``pair`` (old, new) over the recorded trajectory, from a reset, in
    lockstep: at every step both are timed on the same state, ``pair[first]`` first, so both see the same load."""
    sides = []
    for ctrl, tp in zip(pair, types):
        ctrl.reset()
        sides.append((ctrl, tp.VehicleState(), tp.Reference()))
    ns = np.empty((2, len(ts)), dtype=np.int64)
    perf = time.perf_counter_ns
    order = (first, 1 - first)
    for k in range(len(ts)):
        r = rs[k]
        for i in order:
            ctrl, st, ref = sides[i]
            st.set_from_vector(xs[k])
            ref.position_m[:], ref.velocity_m_s[:], ref.acceleration_m_s2[:] = r[0:3], r[3:6], r[6:9]
            ref.yaw_rad, ref.yaw_rate_rad_s = float(r[9]), float(r[10])
            t0 = perf()
            ctrl.update(float(ts[k]), st, ref)
            ns[i, k] = perf() - t0
    return ns


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--old", required=True, type=Path)
    ap.add_argument("--config", default=str(ROOT / "configs" / "paper.toml"))
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument("--controllers", nargs="+", default=["ssnn-appc", "px4-pos", "ft-do"])
    args = ap.parse_args(argv)
    old_config, old_registry, old_types = import_old(args.old)
    cfg, cfg_old = load_config(args.config), old_config.load_config(args.config)
    ts, xs, rs = record(cfg, args.controllers[0], args.steps)
    types = (old_types, sys.modules["offboard.control.types"])
    pairs = {n: (old_registry.make_controller(n, cfg_old), make_controller(n, cfg)) for n in args.controllers}
    for pair in pairs.values():  # compile / load every kernel before timing
        replay(pair, types, ts[:50], xs[:50], rs[:50], 0)
    print(f"load average {os.getloadavg()}, {args.steps} steps x {args.rounds} rounds, {args.config}")
    res: dict = {name: [] for name in args.controllers}
    for rnd in range(args.rounds):
        for name, pair in pairs.items():
            ns = replay(pair, types, ts, xs, rs, rnd % 2) / 1e3
            res[name].append([(np.median(side), np.percentile(side, 99)) for side in ns])
        last = {n: res[n][-1] for n in args.controllers}
        print(f"round {rnd + 1}: " + "  ".join(f"{n} old {o[0]:.2f}/{o[1]:.1f} new {w[0]:.2f}/{w[1]:.1f}"
                                              for n, (o, w) in last.items()))
    print(f"load average {os.getloadavg()}")
    print("median over the rounds of each round's median and p99 (us); new/old: the median of the rounds' ratios")
    print(f"{'controller':12s} {'old med':>8s} {'new med':>8s} {'new/old':>8s} {'old p99':>8s} {'new p99':>8s}")
    for name in args.controllers:
        a = np.array(res[name])  # rounds x (old, new) x (median, p99)
        print(f"{name:12s} {np.median(a[:, 0, 0]):8.2f} {np.median(a[:, 1, 0]):8.2f} "
              f"{np.median(a[:, 1, 0] / a[:, 0, 0]):8.3f} {np.median(a[:, 0, 1]):8.1f} {np.median(a[:, 1, 1]):8.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
