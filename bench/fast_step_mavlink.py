"""The fast-step front end over MAVLink in lockstep (simbridge --lockstep-fast-step), judged on the true flight
(simbridge --truth), beside the offline sweep of the same cells and seeds (not a test).

    python bench/fast_step_mavlink.py --rates 50 --jitters 0 0.1 0.3 --seeds 0 1 2 \\
        --offline runs/sweep-realistic-rates-map
    python bench/fast_step_mavlink.py --rates 50 --seeds 0 1 2 16 --spec configs/sweeps/realistic-rates-map-20.toml \\
        --offline runs/sweep-realistic-rates-map-20

x500.toml, torque output, figure8, the realistic estimate at each state rate and jitter, and the spec's [sweep] set
(configs/sweeps/realistic-rates-map.toml: the cascade at its own 500 Hz step, the predictor between estimates). Each
setpoint buys one fast step (2 ms); simbridge streams the estimate on its schedule inside it and answers every
setpoint with SYSTEM_TIME (and the state frame when an estimate fell due). The offline column is the sweep's row of
the same cell and seed (its results.csv); the two draw the estimate's noise in another order (offline once per
estimate on its own generator, simbridge once per estimate on its own), so they agree in distribution, not number
for number.
"""

from __future__ import annotations

import argparse
import csv
import sys
import tomllib
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import ROOT, fmt, run_service, service_cmd, temp_dir  # noqa: E402

from offboard.report.truth import true_flight  # noqa: E402

SPEC = ROOT / "configs" / "sweeps" / "realistic-rates-map.toml"


def offline_rows(folder: Path | None) -> dict:
    """(rate, jitter, seed) -> the sweep's ssnn-appc row."""
    if folder is None or not (folder / "results.csv").exists():
        return {}
    return {(float(r["noise.state_rate_hz"]), float(r["noise.jitter"]), int(r["repeat"])): r
            for r in csv.DictReader(open(folder / "results.csv")) if r["controller"] == "ssnn-appc"}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rates", type=float, nargs="+", default=[250.0, 100.0, 50.0])
    ap.add_argument("--jitters", type=float, nargs="+", default=[0.0, 0.1, 0.3])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--offline", type=Path, default=ROOT / "runs" / "sweep-realistic-rates-map")
    ap.add_argument("--spec", type=Path, default=SPEC, help="the sweep spec whose config and [sweep] set are flown "
                    "(default: configs/sweeps/realistic-rates-map.toml)")
    a = ap.parse_args(argv)
    spec = tomllib.loads(a.spec.read_text())["sweep"]
    config = (a.spec.resolve().parent / spec["config"]).resolve()
    off = offline_rows(a.offline)
    print("| state rate (Hz) | jitter | seed | offline: outcome, true RMS 10-30 / 40-60 (m) | MAVLink lockstep: "
          "service / true flight, true RMS 10-30 / 40-60 (m) |\n|---|---|---|---|---|", flush=True)
    for rate in a.rates:
        for jit in a.jitters:
            for seed in a.seeds:
                o = off.get((rate, jit, seed))
                o_txt = "-" if o is None else (f"{o['outcome']}, {fmt(_f(o['rms_position_10_30_m']), 4)} / "
                                               f"{fmt(_f(o['rms_position_40_60_m']), 4)}")
                sets = [f"noise.seed={seed}", f"noise.state_rate_hz={rate:g}", f"noise.jitter={jit:g}", *spec["set"]]
                with temp_dir("fast-step") as tmp:
                    truth = Path(tmp) / "truth.csv"
                    extra = ["--config", config, "--controller", "ssnn-appc", "--mission", "figure8"]
                    for s in sets:
                        extra += ["--set", s]
                    extra.append(f"--sim-args=--truth {truth} --after-handover-s 0")
                    s = run_service(service_cmd(Path(tmp) / "run", "torque", lockstep=True, extra=extra),
                                    lost_ok=True, timeout_s=1800.0)
                    t = true_flight(Path(tmp) / "run", truth)
                print(f"| {rate:g} | {100 * jit:.0f}% | {seed} | {o_txt} | {s['outcome']} / {t['outcome']}, "
                      f"{fmt(t['rms_10_30'], 4)} / {fmt(t['rms_40_60'], 4)} |", flush=True)
    return 0


def _f(v):
    return float(v) if v not in ("", None) else None


if __name__ == "__main__":
    raise SystemExit(main())
