"""PX4 without a global position (EKF2 on vision or motion capture, no GPS): the service enters OFFBOARD before it
arms, and a refused hold becomes LAND (offboard/service/dialects.py). Measured on the real PX4 SIH with a
motion-capture pose (tests/sitl_mocap.py): armed in AUTO/LOITER it is refused for as long as one asks ("Arming
denied: Resolve system health failures first"), since PX4 gives a multirotor that mode only with a global position
(commander ModeUtil/mode_requirements.cpp). No process is started here: the dialect runs against stand-ins."""

from __future__ import annotations

import pytest

from offboard.mavlink.protocol import M, PX4Mode
from offboard.service import dialects
from offboard.service.dialects import PX4Dialect, no_global_position

GPS_FLAGS = 831  # PX4 SIH on GPS, ready (ESTIMATOR_STATUS, measured): absolute horizontal position among them
MOCAP_FLAGS = 431  # PX4 SIH on the motion-capture pose, ready (measured): relative, no absolute


class Target:
    def assume(self, **kw):
        pass


class Link:
    """Records every command; DO_SET_MODE answers from ``refuse`` (custom mode -> result), else ACCEPTED."""

    def __init__(self, refuse=None):
        self.target, self.sent, self.refuse = Target(), [], refuse or {}

    def command(self, cmd, params, **kw):
        if cmd == M.MAV_CMD_DO_SET_MODE:
            mode = next(m for m in PX4Mode if m.main_sub == tuple(params[1:3]))
            self.sent.append(mode.name)
            return self.refuse.get(mode, M.MAV_RESULT_ACCEPTED)
        return M.MAV_RESULT_ACCEPTED


class Session:
    class cfg:  # noqa: N801 (the config's shape, as far as the dialect reads it)
        class service:  # noqa: N801
            command_ack_timeout_s = 0.5

    def __init__(self, link):
        self.link, self.lockstep, self.took_over, self.said = link, False, False, []
        self.on_message = None
        self.decoder = type("D", (), {"att_ms": 1234})()

    def say(self, text):
        self.said.append(text)

    def with_retries(self, what, fn):
        return fn()

    def wait_first_state(self):
        pass


@pytest.fixture
def fly(monkeypatch):
    """preflight with the vehicle's estimator reporting ``flags``: the order of what was done."""
    def run(flags):
        link = Link()
        s = Session(link)
        d = PX4Dialect()
        monkeypatch.setattr(dialects.readiness, "negotiate_rates", lambda s: None)
        monkeypatch.setattr(d, "get_ready", lambda s, watch: setattr(watch, "flags", flags))
        monkeypatch.setattr(d, "_prove_life", lambda s: None)
        monkeypatch.setattr(d, "arm", lambda s, watch: link.sent.append("arm"))
        zero = d.preflight(s)
        return link.sent, s, zero
    return run


def test_the_flags_say_whether_there_is_a_global_position():
    assert no_global_position(MOCAP_FLAGS)
    assert not no_global_position(GPS_FLAGS)
    assert not no_global_position(None)  # no report (lockstep): nothing is known, the usual order
    assert not no_global_position(0)  # no position at all: not ready, which readiness decides, not this


def test_with_gps_it_arms_first_then_offboard(fly):
    sent, s, zero = fly(GPS_FLAGS)
    assert sent == ["arm", "OFFBOARD"] and s.took_over and zero == 1234
    assert not any("no global position" in t for t in s.said)


def test_without_a_global_position_offboard_comes_first(fly):
    sent, s, zero = fly(MOCAP_FLAGS)
    assert sent == ["OFFBOARD", "arm"] and s.took_over and zero == 1234
    assert any("no global position" in t and "OFFBOARD first" in t for t in s.said)


def test_a_refused_hold_becomes_land():
    link = Link(refuse={PX4Mode.AUTO_LOITER: M.MAV_RESULT_TEMPORARILY_REJECTED})
    r, asked = PX4Dialect().request_hold(Session(link), land=False)
    assert link.sent == ["AUTO_LOITER", "AUTO_LAND"] and r == M.MAV_RESULT_ACCEPTED
    assert "refused" in asked and "LAND" in asked
    link = Link(refuse={PX4Mode.AUTO_LOITER: -1})  # no answer in time: not a refusal, no LAND
    r, asked = PX4Dialect().request_hold(Session(link), land=False)
    assert link.sent == ["AUTO_LOITER"] and r == -1 and asked == "hold (AUTO/LOITER)"
    link = Link()  # accepted: the hold alone
    r, asked = PX4Dialect().request_hold(Session(link), land=False)
    assert link.sent == ["AUTO_LOITER"] and asked == "hold (AUTO/LOITER)"
    link = Link()
    assert PX4Dialect().request_hold(Session(link), land=True) == (M.MAV_RESULT_ACCEPTED, "LAND")
    assert link.sent == ["AUTO_LAND"]
