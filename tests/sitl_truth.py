"""A real-SITL flight judged by the simulator's truth (tests/sitl.py re-exports :func:`judge_by_truth`).

The truth is the simulator's own state, streamed into the flight's tlog beside the estimate: ArduPilot SITL's
SIM_STATE (lat_int / lon_int in degE7, alt in m) and PX4 SIH's ground truth HIL_STATE_QUATERNION (lat / lon in
degE7, alt in mm; PX4's mavlink fills it from vehicle_global_position_groundtruth, which SIH integrates in ECEF).

How each is turned into the estimate's metres (east, north, up: the paper frame's axes):

* PX4: the projection EKF2 itself maps GPS latitude / longitude with (PX4 lib/geo MapProjection::project: azimuthal
  equidistant on a sphere of 6371 km), about the first truth sample. SIH's simulated GPS is this truth plus noise,
  so truth and LOCAL_POSITION_NED then share the metre (a plain equirectangular map on 6378 km differs by 0.1 %:
  1 cm over the figure8).
* ArduPilot: its SITL's own flat-earth map (as before: north = dlat R, east = dlon R cos(lat0)).
* Altitude: a difference of the message's altitudes (both ellipsoid or both MSL: the datum cancels), up positive.

Time: neither message carries the vehicle's time_boot_ms (SIM_STATE has no time; this PX4's HIL_STATE_QUATERNION
sends time_usec 0), so each truth sample takes the time_boot_ms of the last ATTITUDE before it in the tlog: they
come in one stream, within one ATTITUDE interval (measured on PX4 SIH: the truth's position against its own
integrated velocity fits best at 0 s lag, 1 cm RMS; EKF2's estimate against it at -0.17 to +0.07 s; the
service's rows against the tlog's LOCAL_POSITION_NED at -5 ms).
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

EARTH_RADIUS_M = 6378137.0  # the equirectangular map of ArduPilot's SIM_STATE (as simbridge's geodetic_to_ned)
PX4_EARTH_RADIUS_M = 6371000.0  # PX4 lib/geo CONSTANTS_RADIUS_OF_EARTH, EKF2's MapProjection sphere
LAG_SEARCH_S = 0.5  # the lags tried between two position series: +-0.5 s (0.45 s at 1.5 m/s would be 0.7 m)
LAG_STEP_S = 0.005
ROW_LAG_TOLERANCE_S = 0.02  # rows further than this off the vehicle's clock are re-timed (one 50 Hz interval)
END_WINDOW_S = 1.0  # the truth's last second: its vertical speed says whether the flight ended at rest


def px4_project(lat_deg, lon_deg, lat0_deg: float, lon0_deg: float):
    """PX4's MapProjection::project (lib/geo): latitude / longitude (deg) to (north, east) metres about
    (lat0, lon0), azimuthal equidistant on a sphere of :data:`PX4_EARTH_RADIUS_M`. Arrays or floats."""
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    lat0, lon0 = math.radians(lat0_deg), math.radians(lon0_deg)
    cos_d_lon = np.cos(lon - lon0)
    c = np.arccos(np.clip(math.sin(lat0) * np.sin(lat) + math.cos(lat0) * np.cos(lat) * cos_d_lon, -1.0, 1.0))
    k = np.where(np.abs(c) > 1e-12, c / np.where(np.abs(c) > 1e-12, np.sin(c), 1.0), 1.0)
    north = k * (math.cos(lat0) * np.sin(lat) - math.sin(lat0) * np.cos(lat) * cos_d_lon) * PX4_EARTH_RADIUS_M
    east = k * np.cos(lat) * np.sin(lon - lon0) * PX4_EARTH_RADIUS_M
    return north, east


def read_flight(tlog: Path) -> tuple[np.ndarray, np.ndarray]:
    """(truth, estimate) in a flight's tlog, each an array of rows (vehicle time s, x east, y north, z up) in
    metres: the simulator's truth from its first sample (module docstring), the vehicle's LOCAL_POSITION_NED as it
    sent it (its own origin; time_boot_ms). Empty arrays where there is none."""
    from offboard.mavlink.protocol import M  # noqa: F401  (MAVLink 2 before pymavlink.mavutil)
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    raw, est, att_ms = [], [], None
    for _ in range(10_000_000):  # (bounded: a 64 MiB tlog holds fewer messages)
        msg = log.recv_match(type=["ATTITUDE", "LOCAL_POSITION_NED", "SIM_STATE", "HIL_STATE_QUATERNION"])
        if msg is None:
            break
        t = msg.get_type()
        if t == "ATTITUDE":
            att_ms = msg.time_boot_ms
        elif t == "LOCAL_POSITION_NED":
            est.append((msg.time_boot_ms / 1000.0, msg.y, msg.x, -msg.z))
        elif att_ms is not None and t == "SIM_STATE":
            raw.append((att_ms / 1000.0, msg.lat_int * 1e-7, msg.lon_int * 1e-7, float(msg.alt), 0.0))
        elif att_ms is not None:
            raw.append((att_ms / 1000.0, msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3, 1.0))
    log.close()
    return _to_metres(np.array(raw).reshape(-1, 5)), np.array(est).reshape(-1, 4)


def _to_metres(raw: np.ndarray) -> np.ndarray:
    if not len(raw):
        return raw[:, :4]
    lat0, lon0, alt0 = raw[0, 1:4]
    if raw[0, 4]:  # PX4's HIL_STATE_QUATERNION
        north, east = px4_project(raw[:, 1], raw[:, 2], lat0, lon0)
    else:
        north = np.radians(raw[:, 1] - lat0) * EARTH_RADIUS_M
        east = np.radians(raw[:, 2] - lon0) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
    return np.stack([raw[:, 0], east, north, raw[:, 3] - alt0], axis=1)


def read_truth(tlog: Path) -> list[tuple[float, float, float, float]]:
    """The simulator's truth alone (:func:`read_flight`), as a list of (t s, east, north, up)."""
    return [tuple(r) for r in read_flight(tlog)[0]]


def at(series: np.ndarray, t) -> np.ndarray:
    """``series`` (rows of t, x, y, z) linearly interpolated at the times ``t``: an (n, 3) array."""
    return np.stack([np.interp(t, series[:, 0], series[:, k]) for k in (1, 2, 3)], axis=1)


def fit_lag(t: np.ndarray, a: np.ndarray, b: np.ndarray) -> dict:
    """How the positions ``a`` (n, 3) at the times ``t`` best match ``b`` (a series of rows t, x, y, z), a constant
    offset allowed: the lag L (s) for which a(t) - b(t + L) varies least, its mean there (the offset, m) and the RMS
    left over (m). L < 0: ``a`` shows what ``b`` showed -L seconds before (``a`` is late)."""
    best = None
    for lag in np.arange(-LAG_SEARCH_S, LAG_SEARCH_S + LAG_STEP_S / 2, LAG_STEP_S):
        d = a - at(b, t + lag)
        off = d.mean(axis=0)
        rms = float(np.sqrt(np.mean(np.sum((d - off) ** 2, axis=1))))
        if best is None or rms < best["rms_m"] - 1e-9:
            best = {"lag_s": round(float(lag), 3), "offset_m": [round(float(x), 3) for x in off], "rms_m": rms}
    return best


def _rows(run_dir: Path) -> np.ndarray:
    with open(run_dir / "controller.csv") as f:
        return np.array([(float(r["t_s"]), float(r["ref_pos_x"]), float(r["ref_pos_y"]), float(r["ref_pos_z"]),
                          float(r["pos_x"]), float(r["pos_y"]), float(r["pos_z"])) for r in csv.DictReader(f)])


def judge_by_truth(run_dir: Path) -> dict:
    """The flight of ``run_dir`` judged by the simulator's truth, not by what the service saw: for every
    controller.csv row, the true displacement since the anchor against the reference's, (truth(t) - truth(0)) -
    (ref(t) - ref(0)) (the estimator's offset at the anchor cancels). {"rms_m": {window: RMS of the error norm},
    "max_after_settle_m", "tracked" (the summary's own rule: the error stays under lost_threshold_m after
    settle_s), "estimate_rms_m" (how far the estimate the service flew on was from the truth, the same way),
    "estimate_fit" (:func:`fit_lag` of the tlog's LOCAL_POSITION_NED against the truth: the estimator's lag
    (negative: late), its offset (its origin against the truth's first sample) and its error beyond both), "rows_lag_s" (controller.csv's estimate against the tlog's LOCAL_POSITION_NED: how far
    the rows' clock is off the vehicle's; beyond :data:`ROW_LAG_TOLERANCE_S` the rows are re-timed by it),
    "rows", "climb_m" (highest true altitude over the start), "end_height_m", "end_speed_m_s" (the truth's mean
    vertical speed over its last :data:`END_WINDOW_S`: at rest, or not)}."""
    summary = json.loads((run_dir / "summary.json").read_text())
    zero_s = summary["reference_zero_boot_ms"] / 1000.0
    truth, lpos = read_flight(run_dir / "flight.tlog")
    if len(truth) < 10:
        raise AssertionError(f"no simulator truth in {run_dir / 'flight.tlog'} ({len(truth)} samples)")
    rows = _rows(run_dir)
    ref, est = rows[:, :4], rows[:, 4:]
    tt = zero_s + ref[:, 0]
    rows_lag = fit_lag(tt, est, lpos)["lag_s"] if len(lpos) >= 10 else 0.0
    if abs(rows_lag) > ROW_LAG_TOLERANCE_S:  # the row at t shows the vehicle's state at t + lag: judge it there
        tt = tt + rows_lag
    pos = at(truth, tt)
    # the anchor: a moment where the estimate is taken to be the truth (the estimator's offset cancels), the first
    # row's (the vehicle on the ground, or just off it where the first rows came late), or the one the run names
    # ("truth_anchor": tests/sitl_yardstick.py, whose rows start after the autopilot's own take-off); the truth is
    # moved into the estimate's frame there, then measured against the reference
    anchor = summary.get("truth_anchor") or {}
    anchor_s = anchor["boot_ms"] / 1000.0 if anchor else tt[0]
    est_a = np.array(anchor["ref_m"], dtype=float) if anchor else est[0]
    true0 = at(truth, [anchor_s])[0]
    err = np.linalg.norm((pos - true0 + est_a) - ref[:, 1:], axis=1)
    est_err = np.linalg.norm((est - est[0]) - (pos - pos[0]), axis=1)  # the estimate's own error, same footing
    rule = summary["tracking_rule"]
    rms = {}
    for a, b in ((10.0, 30.0), (40.0, 60.0)):
        sel = (ref[:, 0] >= a) & (ref[:, 0] <= b)
        rms[f"{a:g}-{b:g}"] = float(np.sqrt(np.mean(err[sel] ** 2))) if sel.any() else None
    late = err[ref[:, 0] >= rule["settle_s"]]
    worst = float(late.max()) if late.size else float(err.max())
    # the ground: the lowest true altitude up to the anchor (the vehicle stands there before it takes off; the
    # anchor's own altitude is the ground only when the first row comes before the take-off: a late first row, on a
    # loaded host, would count the climb it missed as a landing below the ground)
    t_ground = anchor_s if anchor else zero_s
    before = truth[truth[:, 0] <= t_ground, 3]
    ground = float(before.min()) if before.size else float(np.interp(t_ground, truth[:, 0], truth[:, 3]))
    after = truth[truth[:, 0] >= zero_s]
    last = truth[truth[:, 0] >= truth[-1, 0] - END_WINDOW_S]
    span = float(last[-1, 0] - last[0, 0])
    end_speed = abs(float(last[-1, 3] - last[0, 3])) / span if span > 0 else float("inf")
    flown = lpos[(lpos[:, 0] >= tt[0]) & (lpos[:, 0] <= tt[-1])] if len(lpos) else lpos
    return {"rms_m": rms, "max_after_settle_m": worst, "tracked": worst < rule["lost_threshold_m"],
            "estimate_rms_m": float(np.sqrt(np.mean(est_err ** 2))),
            "estimate_fit": fit_lag(flown[:, 0], flown[:, 1:], truth) if len(flown) >= 10 else None,
            "rows_lag_s": rows_lag,
            "rows": len(ref), "climb_m": float(after[:, 3].max() - ground), "end_height_m": float(after[-1, 3] - ground),
            "end_speed_m_s": end_speed,
            "summary": summary}
