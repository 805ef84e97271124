"""The estimate a controller flies on against the simulator's truth, in one flight's tlog: a figure (PNG) and the
figures behind it (JSON on stdout). For docs/results/sitl.md's PX4 section (EKF2 against SIH's truth in hover).

    python bench/sitl_truth_figure.py RUN_FOLDER --out docs/results/sitl-px4-ekf2-hover.png [--from 10 --to 40]

RUN_FOLDER is a flight's folder (flight.tlog; bench/sitl_table.py's or tests/sitl_yardstick.py's). The truth
(tests/sitl_truth.py read_flight) is moved into the estimate's frame at the first LOCAL_POSITION_NED of the
window (on the ground before the take-off, where the window starts there), as the judge does; the figure shows
east, north and up of both, the error's norm, and, where the tlog has GPS_RAW_INT, the simulated GPS's fixes.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import numpy as np  # noqa: E402

import sitl_truth  # noqa: E402


def gps_fixes(tlog: Path) -> np.ndarray:
    """GPS_RAW_INT in the tlog: rows (vehicle time s, lat deg, lon deg, alt m), stamped by the last ATTITUDE."""
    from offboard.mavlink.protocol import M  # noqa: F401  (MAVLink 2 before pymavlink.mavutil)
    from pymavlink import mavutil

    log, out, att_ms = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega"), [], None
    for _ in range(10_000_000):
        msg = log.recv_match(type=["ATTITUDE", "GPS_RAW_INT", "HIL_STATE_QUATERNION"])
        if msg is None:
            break
        if msg.get_type() == "ATTITUDE":
            att_ms = msg.time_boot_ms
        elif att_ms is not None and msg.get_type() == "GPS_RAW_INT":
            out.append((att_ms / 1000.0, msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3))
    log.close()
    return np.array(out).reshape(-1, 4)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--from", dest="t0", type=float, default=None, help="window start (vehicle time s)")
    ap.add_argument("--to", dest="t1", type=float, default=None, help="window end (vehicle time s)")
    a = ap.parse_args(argv)
    truth, est = sitl_truth.read_flight(a.run / "flight.tlog")
    lo = a.t0 if a.t0 is not None else max(truth[0, 0], est[0, 0])
    hi = a.t1 if a.t1 is not None else min(truth[-1, 0], est[-1, 0])
    est = est[(est[:, 0] >= lo) & (est[:, 0] <= hi)]
    t = est[:, 0]
    true = sitl_truth.at(truth, t)
    true = true - true[0] + est[0, 1:]  # the truth in the estimate's frame at the window's first sample
    err = est[:, 1:] - true
    fit = sitl_truth.fit_lag(t, est[:, 1:], truth)
    figures = {"run": str(a.run), "window_s": [round(lo, 2), round(hi, 2)], "samples": int(len(t)),
               "error_rms_m": {k: round(float(np.sqrt(np.mean(err[:, i] ** 2))), 3) for i, k in enumerate("enu")},
               "error_max_m": round(float(np.linalg.norm(err, axis=1).max()), 3), "fit": fit}
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, 1, figsize=(9, 9), sharex=True)
    gps = gps_fixes(a.run / "flight.tlog")
    if len(gps):
        gps = gps[(gps[:, 0] >= lo) & (gps[:, 0] <= hi)]
        lat0, lon0, alt0 = truth_origin(a.run / "flight.tlog")
        north, east = sitl_truth.px4_project(gps[:, 1], gps[:, 2], lat0, lon0)
        g = np.stack([east, north, gps[:, 3] - alt0], axis=1)  # the truth's frame, then the estimate's (as the truth)
        g = g - sitl_truth.at(truth, [t[0]])[0] + est[0, 1:]
    for i, name in enumerate(("east", "north", "up")):
        ax = axes[i]
        ax.plot(t, true[:, i], "k-", lw=1.5, label="truth (SIH)")
        ax.plot(t, est[:, 1 + i], "C0-", lw=1, label="estimate (EKF2, LOCAL_POSITION_NED)")
        if len(gps):
            ax.plot(gps[:, 0], g[:, i], "C1.", ms=2, label="simulated GPS fix")
        ax.set_ylabel(f"{name} (m)")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[3].plot(t, np.linalg.norm(err, axis=1), "C3-", lw=1)
    axes[3].set_ylabel("|estimate - truth| (m)")
    axes[3].set_xlabel("vehicle time (s)")
    fig.suptitle(f"{a.run.name}: estimate against the truth, RMS e/n/u {figures['error_rms_m']} m")
    fig.tight_layout()
    a.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(a.out, dpi=90)
    print(json.dumps(figures))
    return 0


def truth_origin(tlog: Path) -> tuple[float, float, float]:
    """The first truth sample's latitude, longitude (deg) and altitude (m): the origin read_flight measures from."""
    from offboard.mavlink.protocol import M  # noqa: F401
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    try:
        msg = log.recv_match(type=["HIL_STATE_QUATERNION"])
        return msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3
    finally:
        log.close()


if __name__ == "__main__":
    sys.exit(main())
