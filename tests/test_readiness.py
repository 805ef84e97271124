"""The readiness rules of issue 22 without a vehicle: estimator flags, the stream-rate ladder, the SITL finder."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

import sitl
from offboard.config import load_config
from offboard.mavlink.protocol import M
from offboard.service.link import LinkError
from offboard.service.readiness import estimator_missing, negotiate_rates


def test_estimator_flags_as_the_real_firmware_reports_them():
    # ArduCopter SITL, measured: 0x400 at boot, 0xa7 once tilt and yaw are aligned (constant position mode, no GPS),
    # 0x33f once "EKF3 IMU0 is using GPS" (LOCAL_POSITION_NED starts then); PX4 SIH: 0xa4, then 0x3ff
    assert "initialisation" in estimator_missing(0x400, "ardupilot")
    early = estimator_missing(0xA7, "ardupilot")
    assert "horizontal position" in early and any("constant position" in m for m in early)
    assert estimator_missing(0x33F, "ardupilot") == []
    assert estimator_missing(0x3FF, "px4") == []  # PX4 sets the constant-position bit even when ready
    assert "horizontal position" in estimator_missing(0xA4, "px4")


class _Link:
    """SET_MESSAGE_INTERVAL as ArduCopter answers it at SCHED_LOOP_RATE 400: DENIED under a 3 ms interval."""

    def __init__(self, floor_us: float):
        self.floor_us, self.asked = floor_us, []

    def set_message_interval(self, mid, rate_hz, on_message=None):
        self.asked.append((mid, rate_hz))
        return M.MAV_RESULT_ACCEPTED if int(1e6 / rate_hz) // 1000 * 1000 >= self.floor_us else M.MAV_RESULT_DENIED


def _session(link, **service):
    cfg = load_config(sitl.ROOT / "configs" / "paper.toml", tuple(f"service.{k}={v}" for k, v in service.items()))
    said = []
    return SimpleNamespace(cfg=cfg, link=link, on_message=lambda m: None, say=said.append, said=said)


def test_a_refused_rate_is_asked_again_lower_until_granted():
    s = _session(_Link(3000.0))
    granted = negotiate_rates(s)
    assert set(granted) == {M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED}
    assert all(300.0 < hz <= 333.4 for hz in granted.values())  # 1000 * 0.8^5 = 328 Hz, a 3 ms interval
    assert len(s.link.asked) == 12 and any("granted at 328 Hz" in t for t in s.said)


def test_every_rate_refused_is_a_clear_error():
    s = _session(_Link(1e9), min_state_rate_hz=50.0)
    with pytest.raises(LinkError, match="refused every stream rate.*min_state_rate_hz 50 Hz"):
        negotiate_rates(s)


def test_a_missing_sitl_is_a_skip_reason(monkeypatch, tmp_path):
    monkeypatch.setenv("ARDUPILOT_SITL", str(tmp_path / "nowhere"))
    monkeypatch.setenv("PX4_SITL", str(tmp_path / "nowhere"))
    assert "no ArduCopter SITL binary" in sitl.find_arducopter().why
    assert "no PX4 SITL" in sitl.find_px4().why
