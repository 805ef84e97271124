"""simbridge's ArduPilot personality against the real ArduCopter SITL (issue 22, the conformance test): one client
script (tests/wire_transcript.py) talks to both, and every difference on the points a client relies on must be one
of KNOWN, with its reason. Skipped, with the reason, where the SITL is absent.

Reported, not compared (they differ and nothing of ours depends on them): the first HEARTBEAT's base_mode (the real
one has GUIDED_ENABLED (8) set even in STABILIZE: 89 against 81) and system_status (BOOT (1) at boot, then STANDBY;
simbridge STANDBY at once); STATUSTEXT wording ("Arming motors" / "Armed by external command", "No such mode 99" /
"Mode change to 99 failed"); parameters simbridge does not have (SCHED_LOOP_RATE, MOT_SPOOL_TIME, ARMING_CHECK,
MOT_THST_HOVER); LOCAL_POSITION_NED only once the EKF uses GPS (~42 s of the real vehicle's time after boot) against
at once; the 2 s arming delay and MOT_SPOOL_TIME of the real motors.
"""

from __future__ import annotations

import json

import pytest

import sitl
import wire_transcript

FOUND = sitl.find_arducopter()
pytestmark = pytest.mark.skipif(bool(FOUND.why), reason=FOUND.why or "ArduCopter SITL present")

KNOWN = {
    "unrequested": "ArduCopter starts TIMESYNC requests of its own (the service answers them, session._on_timesync); "
                   "simbridge sends only HEARTBEAT unasked",
    "interval_answers.ATTITUDE": "ArduCopter refuses intervals below its scheduler's (3 ms at SCHED_LOOP_RATE 400: "
                                 "DENIED and 'Increase SCHED_LOOP_RATE'); simbridge takes any down to its 1 ms step, "
                                 "which its paper-rate (1 kHz) real-time and lockstep modes need. Not changed: the "
                                 "service steps down on a refusal and flies on the rate it measures",
    "interval_answers.LOCAL_POSITION_NED": "as ATTITUDE",
    "interval_answers.EKF_STATUS_REPORT": "simbridge has no estimator (its state is ready at once): UNSUPPORTED; the "
                                          "service then judges readiness by LOCAL_POSITION_NED alone",
    "interval_answers.unknown id 60000": "ArduCopter answers DENIED ('No ap_message for mavlink id'), simbridge "
                                         "UNSUPPORTED; the service takes both as a refusal",
    "acks.disarm": "after 1 s of thrust 0.05 the real motors are spooled and its land detector no longer says landed: "
                   "in LAND a disarm is FAILED and it disarms itself on touchdown; simbridge disarms at once",
}


def test_simbridge_ardupilot_speaks_as_arducopter_sitl_does(tmp_path):
    real = wire_transcript.record("sitl", speedup=5.0)
    ours = wire_transcript.record("simbridge")
    (tmp_path / "transcripts.json").write_text(json.dumps({"sitl": real, "simbridge": ours}, indent=1, default=str))
    diffs = wire_transcript.differences(real, ours)
    print("\n" + "\n".join(diffs))
    unknown = [d for d in diffs if d.split(":", 1)[0] not in KNOWN]
    assert not unknown, "differences from the real ArduCopter SITL without a reason:\n" + "\n".join(unknown)
    # the points both must share, stated outright
    for t in (real, ours):
        assert t["heartbeat"]["autopilot"] == 3 and t["heartbeat"]["type"] == 2 and t["heartbeat"]["custom_mode"] == 0
        assert t["acks"]["GUIDED_NOGPS"] == 0 and t["acks"]["arm"] == 0 and t["acks"]["LAND"] == 0
        assert t["acks"]["mode 99"] == 4 and t["acks"]["mode without CUSTOM flag"] == 2  # FAILED, DENIED
        assert t["params"]["GUID_TIMEOUT"] == 3.0 and t["params"]["GUID_OPTIONS set 8"] == 8.0
        assert [e["kind"] for e in t["sequence"][:2]] == ["COMMAND_ACK", "HEARTBEAT"]  # mode: ACK, then HEARTBEAT
    # it grants 333 Hz at SCHED_LOOP_RATE 400 (a 3 ms interval); a Python client on a loaded machine may miss some
    # of the 1667 a second that x5 makes, never get more
    assert 200.0 < real["rates_hz"]["ATTITUDE"] < 340.0
