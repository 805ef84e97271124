"""Another checkout's controllers against this one's, interleaved in one process (not a test): the per-step cost
of ``update`` (median and p99) on one replayed trajectory.

Usage: python bench/bench_interleave.py --old DIR [--config FILE] [--steps N] [--rounds R] [--controllers NAME ...]

DIR is a checkout (``git worktree add --detach DIR <commit>``); its ``offboard`` package is copied to a temporary
directory as ``offboard_old`` and imported beside this one (``offboard``). The states and references are recorded
once, from this checkout's first controller flying the config's scenario on its plant; then, round after round,
every controller of both checkouts replays them from a reset, which of the two goes first alternating. Each
round's median and p99 (us) are printed, then the median over the rounds and the ratio new / old.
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


def replay(ctrl, types, ts, xs, rs) -> np.ndarray:
    """ns per ``update`` over the recorded trajectory, from a reset."""
    ctrl.reset()
    st, ref = types.VehicleState(), types.Reference()
    ns = np.empty(len(ts), dtype=np.int64)
    perf = time.perf_counter_ns
    for k in range(len(ts)):
        st.set_from_vector(xs[k])
        r = rs[k]
        ref.position_m[:], ref.velocity_m_s[:], ref.acceleration_m_s2[:] = r[0:3], r[3:6], r[6:9]
        ref.yaw_rad, ref.yaw_rate_rad_s = float(r[9]), float(r[10])
        t0 = perf()
        ctrl.update(float(ts[k]), st, ref)
        ns[k] = perf() - t0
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
    sides = {"old": (old_registry, old_types, cfg_old),
             "new": (sys.modules["offboard.control.registry"], sys.modules["offboard.control.types"], cfg)}
    ctrls = {(side, name): reg.make_controller(name, c) for side, (reg, _, c) in sides.items()
             for name in args.controllers}
    for (side, _), ctrl in ctrls.items():  # compile / load every kernel before timing
        replay(ctrl, sides[side][1], ts[:50], xs[:50], rs[:50])
    print(f"load average {os.getloadavg()}, {args.steps} steps x {args.rounds} rounds, {args.config}")
    res: dict = {k: [] for k in ctrls}
    for rnd in range(args.rounds):
        order = ("old", "new") if rnd % 2 == 0 else ("new", "old")
        for name in args.controllers:
            for side in order:
                ns = replay(ctrls[(side, name)], sides[side][1], ts, xs, rs) / 1e3
                res[(side, name)].append((np.median(ns), np.percentile(ns, 99)))
        print(f"round {rnd + 1}: " + "  ".join(f"{n} {s} {res[(s, n)][-1][0]:.2f}/{res[(s, n)][-1][1]:.1f}"
                                              for n in args.controllers for s in ("old", "new")))
    print(f"load average {os.getloadavg()}")
    print(f"{'controller':12s} {'old med':>8s} {'new med':>8s} {'new/old':>8s} {'old p99':>8s} {'new p99':>8s}")
    for name in args.controllers:
        o, n = np.array(res[("old", name)]), np.array(res[("new", name)])
        om, nm = np.median(o[:, 0]), np.median(n[:, 0])
        print(f"{name:12s} {om:8.2f} {nm:8.2f} {nm / om:8.3f} {np.median(o[:, 1]):8.1f} {np.median(n[:, 1]):8.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
