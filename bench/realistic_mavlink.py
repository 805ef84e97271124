"""Issue 19: the realistic estimate over MAVLink in lockstep, judged on the true flight (simbridge --truth), beside
the same seeds offline (not a test).

    python bench/realistic_mavlink.py                                  # x500.toml, torque, figure8, seeds 0-2
    python bench/realistic_mavlink.py --config configs/airframes/x500_autopilot.toml --output attitude

For each seed: the offline run (``simulate``, the sweep's code) and the lockstep flight with the same [noise] seed;
their true RMS over 10-30 s and 40-60 s side by side. The two draw the estimate's noise in a different order (offline
once per controller step, simbridge once per plant step), so they agree in distribution, not number for number.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import ROOT, fmt, run_service, service_cmd, temp_dir  # noqa: E402

from offboard.config import load_config  # noqa: E402
from offboard.mission import load_mission  # noqa: E402
from offboard.report.truth import true_flight  # noqa: E402
from offboard.runlog import summarize  # noqa: E402
from offboard.sim import run_simulation  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", type=Path, default=ROOT / "configs" / "airframes" / "x500.toml")
    ap.add_argument("--output", default="torque", choices=("torque", "attitude", "rates"))
    ap.add_argument("--controller", default="ssnn-appc")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    a = ap.parse_args(argv)
    print(f"| seed | offline RMS 10-30 / 40-60 (m) | MAVLink lockstep true RMS 10-30 / 40-60 (m) | outcomes |\n"
          f"|---|---|---|---|")
    for seed in a.seeds:
        off = "-"
        if a.output == "torque":  # offline flies the torque output (the cascade straight into the plant)
            cfg = load_config(a.config, [f"noise.seed={seed}"])
            s = summarize(run_simulation(cfg, a.controller, progress=False, mission=load_mission("figure8")))
            r = s["rms_position_m"]
            off = f"{fmt(r['10-30'], 4)} / {fmt(r['40-60'], 4)} ({s['outcome']})"
        with temp_dir("realistic") as tmp:
            truth = Path(tmp) / "truth.csv"
            s = run_service(service_cmd(Path(tmp) / "run", a.output, lockstep=True, extra=[
                "--config", a.config, "--controller", a.controller, "--mission", "figure8", "--set",
                f"noise.seed={seed}", f"--sim-args=--truth {truth}"]), lost_ok=True)
            t = true_flight(Path(tmp) / "run", truth)
        print(f"| {seed} | {off} | {fmt(t['rms_10_30'], 4)} / {fmt(t['rms_40_60'], 4)} | service: {s['outcome']}, "
              f"true flight: {t['outcome']} (estimate error RMS {t['estimate_rms']:.3f} m) |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
