"""PX4 SIH's EKF2 against its truth: a fresh SIH (parameters optionally set), the estimator's and the simulated
GPS's streams added to the tlog, then PX4's own position controller (tests/sitl_yardstick.py) flying each mission
in turn, each judged by the truth (tests/sitl_truth.py). For docs/results/sitl.md's "Is the truth right?".

    nice -n 5 python bench/sitl_ekf2_probe.py --out /tmp/t22p/p4 configs/missions/hover-long.toml figure8
    nice -n 5 python bench/sitl_ekf2_probe.py --out /tmp/t22p/p3 --param EKF2_NOAID_NOISE=0.2 \
        configs/missions/hover-long.toml figure8
    python bench/sitl_truth_figure.py /tmp/t22p/p4/hover-long --out docs/results/sitl-px4-ekf2-hover.png

One JSON line per flight: the judge's figures, "estimate_fit" (EKF2 against the truth, best offset and lag out)
among them. Each flight's folder is ``OUT/<mission name>``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import sitl  # noqa: E402
import sitl_yardstick  # noqa: E402
from offboard.mavlink.protocol import M  # noqa: E402

CONFIG = "configs/airframes/sih_autopilot.toml"
# what the tlog gets beside the yardstick's own streams (msg id, Hz of the vehicle's time): GLOBAL_POSITION_INT,
# GPS_RAW_INT (the simulated GPS's fixes), ESTIMATOR_STATUS (EKF2's flags and its own accuracy)
EXTRA_STREAMS = ((33, 50.0), (24, 10.0), (230, 5.0))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--instance", type=int, default=3, help="the first SITL instance tried (default 3)")
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="a PX4 parameter (float)")
    ap.add_argument("missions", nargs="+")
    a = ap.parse_args(argv)
    found = sitl.find_px4()
    if found.why:
        print(found.why, file=sys.stderr)
        return 2
    params = {k: float(v) for k, v in (p.split("=", 1) for p in a.param)}
    v = sitl.px4(found, 1.0, first_instance=a.instance)
    try:
        sitl.start_ready(v, 120.0, params)
        _streams(v.port)
        for mission in a.missions:
            run = a.out / Path(mission).stem
            sitl_yardstick.fly("px4", v.port, mission, CONFIG, run)
            sitl_yardstick.settle_on_ground("px4", v.port)
            j = sitl.judge_by_truth(run)
            j.pop("summary")
            print(json.dumps({"mission": mission, "params": params, "run": str(run), **j}), flush=True)
    finally:
        v.stop()
    return 0


def _streams(port: int) -> None:
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=247, source_component=190,
                                      dialect="ardupilotmega")
    try:
        hb = conn.wait_heartbeat(timeout=10)
        for mid, hz in EXTRA_STREAMS:  # (intervals persist until PX4 restarts)
            conn.mav.command_long_send(hb.get_srcSystem(), 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mid, 1e6 / hz,
                                       0, 0, 0, 0, 0)
    finally:
        conn.close()


if __name__ == "__main__":
    sys.exit(main())
