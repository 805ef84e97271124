"""The truth judge (tests/sitl_truth.py) on synthetic flights, no SITL: a tlog written here with a known truth, a
known estimator error (an offset and a lag) and a known clock error of the rows, each recovered.

The truth is a PX4 HIL_STATE_QUATERNION (degE7, mm) made with the inverse of PX4's MapProjection, at PX4 SIH's
test field; the vehicle's clock is ATTITUDE's time_boot_ms (HIL_STATE_QUATERNION's time_usec is 0, as this PX4
sends it), LOCAL_POSITION_NED the estimate. A figure8-like path at ~1.5 m/s, so a lag of 0.1 s is 0.15 m.
"""

from __future__ import annotations

import csv
import json
import math
import struct

import numpy as np
import pytest

import sitl_truth
from offboard.mavlink.protocol import M

LAT0, LON0, ALT0 = 47.397742, 8.545594, 488.0  # PX4 SIH's default home (SIH_LOC_LAT0 / LON0 / H0)
ZERO_MS = 5000  # the reference's zero on the vehicle's clock
RATE_HZ = 50.0


def path(t):
    """(east, north, up) m: a lemniscate of 8 m x 4 m at 2.5 m height, ~1.5 m/s."""
    w = 2 * math.pi / 20.0
    return np.stack([4 * np.sin(w * t), 2 * np.sin(2 * w * t), 2.5 + 0 * t], axis=-1)


def reproject(north, east):
    """PX4's MapProjection::reproject (lib/geo): metres about (LAT0, LON0) back to degrees."""
    r = sitl_truth.PX4_EARTH_RADIUS_M
    x, y = north / r, east / r
    c = math.hypot(x, y)
    lat0, lon0 = math.radians(LAT0), math.radians(LON0)
    if c == 0:
        return LAT0, LON0
    lat = math.asin(math.cos(c) * math.sin(lat0) + x * math.sin(c) * math.cos(lat0) / c)
    lon = lon0 + math.atan2(y * math.sin(c), c * math.cos(lat0) * math.cos(c) - x * math.sin(lat0) * math.sin(c))
    return math.degrees(lat), math.degrees(lon)


def write_flight(run, est_offset=(0.0, 0.0, 0.0), est_lag_s=0.0, rows_clock_s=0.0, ref_error_m=0.0):
    """A run folder: flight.tlog (ATTITUDE, LOCAL_POSITION_NED, HIL_STATE_QUATERNION in one stream, 30 s),
    controller.csv (reference = the estimate, less ``ref_error_m`` east: a controller that tracks its estimate to
    that), summary.json. The estimate is the truth ``est_lag_s`` late plus ``est_offset`` (east, north, up); the
    rows' t_s run ``rows_clock_s`` behind the vehicle's clock (row t shows the vehicle's state at t + that)."""
    run.mkdir(parents=True, exist_ok=True)
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    out, rows = bytearray(), []
    for k in range(int(30 * RATE_HZ)):
        t = k / RATE_HZ  # reference time
        boot_ms = ZERO_MS + int(round(t * 1000))
        true = path(t)
        est = path(t - est_lag_s) + np.array(est_offset)
        lat, lon = reproject(true[1], true[0])
        msgs = [mav.attitude_encode(boot_ms, 0, 0, 0, 0, 0, 0),
                mav.local_position_ned_encode(boot_ms, est[1], est[0], -est[2], 0, 0, 0),
                mav.hil_state_quaternion_encode(0, [1, 0, 0, 0], 0, 0, 0, int(round(lat * 1e7)),
                                                int(round(lon * 1e7)), int(round((ALT0 + true[2]) * 1000)),
                                                0, 0, 0, 0, 0, 0, 0, 0)]
        for msg in msgs:
            out += struct.pack(">Q", int(1.8e15 + boot_ms * 1000)) + msg.pack(mav)
        row_t = t - rows_clock_s
        ref = est - np.array([ref_error_m, 0.0, 0.0])
        rows.append((row_t, *ref, *est))
    (run / "flight.tlog").write_bytes(bytes(out))
    with open(run / "controller.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t_s", "ref_pos_x", "ref_pos_y", "ref_pos_z", "pos_x", "pos_y", "pos_z"])
        w.writerows(r for r in rows if r[0] >= 0.0)
    (run / "summary.json").write_text(json.dumps({
        "reference_zero_boot_ms": ZERO_MS, "outcome": "tracked",
        "tracking_rule": {"lost_threshold_m": 2.0, "settle_s": 10.0, "tracked_max_error_m": 0.5}}))
    return run


def test_px4_projection_is_pxs_map_projection_inverted():
    lat, lon = reproject(3.0, -4.0)
    north, east = sitl_truth.px4_project(lat, lon, LAT0, LON0)
    assert float(north) == pytest.approx(3.0, abs=2e-6) and float(east) == pytest.approx(-4.0, abs=2e-6)


def test_a_perfect_flight_is_judged_perfect(tmp_path):
    j = sitl_truth.judge_by_truth(write_flight(tmp_path / "r"))
    assert j["rms_m"]["10-30"] < 0.01 and j["estimate_rms_m"] < 0.01  # (degE7 and mm rounding only)
    assert j["rows_lag_s"] == 0.0 and j["estimate_fit"]["lag_s"] == pytest.approx(0.0, abs=0.006)


def test_a_tracking_error_is_measured(tmp_path):
    j = sitl_truth.judge_by_truth(write_flight(tmp_path / "r", ref_error_m=0.3))
    assert j["rms_m"]["10-30"] == pytest.approx(0.3, abs=0.01)


def test_an_estimator_offset_cancels_and_its_lag_is_recovered(tmp_path):
    """The estimate 0.1 s behind the truth and 0.5 m off: the offset is the frame's (it cancels at the anchor),
    the lag is an error of the estimate the controller flies on, and it shows in the true error."""
    j = sitl_truth.judge_by_truth(write_flight(tmp_path / "r", est_offset=(0.5, -0.3, 0.2), est_lag_s=0.1))
    fit = j["estimate_fit"]
    assert fit["lag_s"] == pytest.approx(-0.1, abs=0.006)  # the estimate shows the truth 0.1 s late
    assert fit["offset_m"] == pytest.approx([0.5, -0.3, 2.7], abs=0.01) and fit["rms_m"] < 0.01  # (truth from 2.5 m)
    t = np.arange(10, 30, 0.02)  # the true error: the lag's, less the lag's at the anchor (the first row, t = 0)
    lagged = np.linalg.norm((path(t) - path(t - 0.1)) - (path(0.0) - path(-0.1)), axis=1)
    assert j["rms_m"]["10-30"] == pytest.approx(float(np.sqrt(np.mean(lagged ** 2))), rel=0.1)
    assert j["estimate_rms_m"] > 0.1


def test_rows_off_the_vehicles_clock_are_re_timed(tmp_path):
    """controller.csv's clock 0.3 s behind the vehicle's (0.45 m at this speed): found from its own estimate
    against the tlog's LOCAL_POSITION_NED, and the truth then taken at the right moment."""
    j = sitl_truth.judge_by_truth(write_flight(tmp_path / "r", rows_clock_s=0.3))
    assert j["rows_lag_s"] == pytest.approx(0.3, abs=0.006)
    assert j["rms_m"]["10-30"] < 0.01


def test_no_truth_is_no_verdict(tmp_path):
    run = write_flight(tmp_path / "r")
    (run / "flight.tlog").write_bytes(b"")
    with pytest.raises(AssertionError, match="no simulator truth"):
        sitl_truth.judge_by_truth(run)
