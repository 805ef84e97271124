"""Per-call cost of the model kernels as Python calls them on the hot path (not a test), this tree against another
checkout of the project (``--other``, e.g. ``git worktree add /tmp/base main``), interleaved in one process.

The other tree's ``offboard`` is loaded as the package ``offboard_other`` (its own files, so its own numba cache), so
both run on the same interpreter, the same cores and the same load, in alternating blocks of calls. Each call is
timed on its own (``perf_counter_ns`` around it: the timer's own cost is in both columns alike). The calls:

* ``plant step (box)``: ``QuadrotorPlant.step3`` of the paper frame, the paper's (65): simbridge's per-step call;
* ``plant step (rotors)``: ``QuadrotorPlant.step`` of the x500 (rotor allocation, ``rotor_step``);
* ``rate loop``: ``AttitudeRateController.state_rates_to_torque`` (the vehicle's rate loop, every plant step);
* ``noise``: ``MeasurementNoise.measure`` of the realistic profile (every estimate);
* ``predictor``: ``StatePredictorKernel`` over a 40 ms horizon of 8 inputs (every estimate, latency compensation).

Usage: python bench/bench_model_kernels.py --other /tmp/base [--calls N] [--block N] [--json FILE]
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def load_other(tree: Path):
    """The other tree's ``offboard`` as the package ``offboard_other``."""
    spec = importlib.util.spec_from_file_location("offboard_other", tree / "offboard" / "__init__.py",
                                                  submodule_search_locations=[str(tree / "offboard")])
    pkg = importlib.util.module_from_spec(spec)
    sys.modules["offboard_other"] = pkg
    spec.loader.exec_module(pkg)
    return "offboard_other"


def cases(pkg: str) -> dict:
    """name -> a call of no arguments, built from package ``pkg``'s modules."""
    mod = lambda name: importlib.import_module(f"{pkg}.{name}")  # noqa: E731
    config, plant, scenario = mod("config"), mod("model.plant"), mod("model.scenario")
    paper = config.load_config(ROOT / "configs" / "paper.toml")
    x500 = config.load_config(ROOT / "configs" / "airframes" / "x500.toml")
    box = plant.QuadrotorPlant(plant.PlantParams.from_model(paper.plant), scenario.initial_state(paper.scenario),
                               0.001, scenario.PaperDisturbance(True, 30.0))
    rotors = plant.QuadrotorPlant(plant.PlantParams.from_model(x500.plant), np.zeros(12), 0.001,
                                  scenario.PaperDisturbance(True, 30.0))
    hover_box, hover_rotors = 0.9 * box.params.mass_kg * 9.81, rotors.params.mass_kg * 9.81
    tq = np.array([0.001, -0.002, 0.0005])
    rate = mod("model.inner_loops").AttitudeRateController((0.0347, 0.0458, 0.0977), (1.5, 1.5, 0.4))
    x = np.array([0.0, 0.0, 1.0, 0.1, 0.0, 0.0, 0.05, -0.03, 0.2, 0.1, -0.2, 0.05])
    noise = mod("model.noise").MeasurementNoise(x500.noise, 0.001)
    clock = [0.0]
    predict = mod("model.predict")
    pred = predict.StatePredictorKernel(plant.PlantParams.from_model(paper.model), predict.TORQUE_INPUTS)
    times, inputs = np.linspace(0.0, 0.035, 8), np.tile([hover_box, 0.001, -0.001, 0.0, 0.0, 0.0, 0.0], (8, 1))
    d, out = np.zeros(6), np.empty(12)

    def box_step():
        box.step3(hover_box, 0.001, -0.002, 0.0005)

    def rotor_step():
        rotors.step(hover_rotors, tq)

    def measure():
        clock[0] += 0.005
        noise.measure(x, clock[0])

    return {"plant step (box)": box_step, "plant step (rotors)": rotor_step,
            "rate loop": lambda: rate.state_rates_to_torque(x, (0.1, -0.2, 0.05), 0.001, False),
            "noise": measure, "predictor": lambda: pred(x, 0.0, 0.04, times, inputs, 8, d, out)}


def run(calls: int, block: int, trees: dict) -> dict:
    """name -> tree -> per-call ns, the trees' blocks alternating (which goes first alternates too)."""
    built = {t: cases(pkg) for t, pkg in trees.items()}
    names = list(next(iter(built.values())))
    got = {n: {t: [] for t in trees} for n in names}
    clock = time.perf_counter_ns
    for n in names:
        for t in trees:  # warm: compile or load, first calls
            for _ in range(200):
                built[t][n]()
        for b in range(max(1, calls // block)):
            order = list(trees) if b % 2 == 0 else list(trees)[::-1]
            for t in order:
                f, sink = built[t][n], got[n][t]
                for _ in range(block):
                    t0 = clock()
                    f()
                    sink.append(clock() - t0)
    return got


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--other", type=Path, required=True, help="the other checkout (its root)")
    ap.add_argument("--calls", type=int, default=40000, help="calls per kernel and tree (default 40000)")
    ap.add_argument("--block", type=int, default=500, help="calls per alternating block (default 500)")
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    trees = {"other": load_other(a.other.resolve()), "this": "offboard"}
    load0 = os.getloadavg()
    got = run(a.calls, a.block, trees)
    load1 = os.getloadavg()
    rows = []
    print(f"load average before {load0[0]:.2f}, after {load1[0]:.2f} (1 min); {a.calls} calls each")
    print(f"| call | other median us | this median us | other p99 us | this p99 us |\n|---|---|---|---|---|")
    for n, by in got.items():
        q = {t: np.percentile(np.array(v) / 1000.0, [50, 99]) for t, v in by.items()}
        rows.append({"call": n, **{f"{t}_{k}": float(q[t][i]) for t in by for i, k in enumerate(("median", "p99"))}})
        print(f"| {n} | {q['other'][0]:.2f} | {q['this'][0]:.2f} | {q['other'][1]:.2f} | {q['this'][1]:.2f} |")
    if a.json:
        a.json.write_text(json.dumps({"load": [load0, load1], "calls": a.calls, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
