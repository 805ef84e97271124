"""Forged messages from the vehicle's own address (issue 23, item 6), full loop over loopback: simbridge in lockstep,
the service, and between them an attacker on the path (:mod:`onpath`: its socket is the address the service pins as
the vehicle), each a process or thread the test starts and stops. Each test broke the service at 2e0221c.

What an unsigned link can promise here (docs/results/trust.md, "Trust on unsigned links"): nothing tells a forged datagram from the
vehicle's, so a forger on the path can always feed the service a state of its own. What it must not be able to do
is make the service refuse the vehicle's real messages: a forged state from the future must not lock the real
states out, and a forged "disarmed" HEARTBEAT must not end the flight while the vehicle's own HEARTBEATs say armed.
"""

from __future__ import annotations

import threading
import time

import pytest

from hostile import M, frame
from onpath import Relay
from service_procs import fly_through_relay, free_port

from offboard.mavlink.protocol import PX4Mode

ENTERED = "armed and in OFFBOARD"
PACED = ("--delay-ms", "0.5")  # simbridge delays each datagram 0.5 ms each way: the flight outlasts its duration


def _fly(tmp, duration_s: float, on_vehicle=None, before=False, attack=None, paced=True):
    """A lockstep flight (torque output) through the relay; ``attack(relay, svc)`` runs in a thread once the vehicle
    is in offboard and must return by itself. Returns (exit code, summary, service stderr, relay)."""
    port = free_port()
    relay = Relay(port, on_vehicle=on_vehicle, before=before)
    relay.start()
    sim_args = ["--udp", port, "--target", f"127.0.0.1:{relay.address[1]}", "--lockstep", "--timeout", 200,
                *(PACED if paced else ())]
    args = ["--udp", port, "--lockstep", "--output", "torque", "--duration", duration_s, "--no-zenoh",
            "--out", tmp / "run"]  # (the relay is the one autopilot on the port: no pin needed)
    code, summary, err = fly_through_relay(tmp, relay, sim_args, args, entered=(ENTERED,), attack=attack)
    return code, summary, err, relay


def _ahead(lead_ms: int, on: threading.Event):
    """Once ``on`` is set, for every state datagram of the vehicle: the same ATTITUDE and LOCAL_POSITION_NED stamped
    ``lead_ms`` later (the vehicle's own values: only the clock is forged), as one datagram."""
    parser = M.MAVLink(None)
    parser.robust_parsing = True
    enc = M.MAVLink(None)
    k = [0]

    def on_vehicle(data: bytes):
        if not on.is_set():
            return ()
        try:
            msgs = parser.parse_buffer(data) or ()
        except Exception:
            return ()
        out = []
        for m in msgs:
            k[0] += 1
            if m.get_type() == "ATTITUDE":
                out.append(frame(enc.attitude_encode(m.time_boot_ms + lead_ms, m.roll, m.pitch, m.yaw, m.rollspeed,
                                                     m.pitchspeed, m.yawspeed), 1, 1, k[0]))
            elif m.get_type() == "LOCAL_POSITION_NED":
                out.append(frame(enc.local_position_ned_encode(m.time_boot_ms + lead_ms, m.x, m.y, m.z, m.vx, m.vy,
                                                               m.vz), 1, 1, k[0]))
        return [b"".join(out)] if out else ()
    return on_vehicle


def test_a_forged_state_from_the_future_does_not_lock_out_the_real_ones(tmp_path):
    """2e0221c: ATTITUDE + LOCAL_POSITION_NED 20 ms ahead of each real pair, from the vehicle's address, were taken;
    every real state after them was refused as "clock went back" and the lockstep vehicle, no longer stepped, was
    lost. A lockstep vehicle's clock moves only by the periods the service's setpoints buy, so a state further ahead
    than that is refused as forged, and the real ones fly the flight to its end. (The forger starts in flight: one
    there before the first state is heard owns the clock from then on, and is flown; docs/results/trust.md.)"""
    on = threading.Event()
    code, s, err, relay = _fly(tmp_path, 6.0, on_vehicle=_ahead(20, on), before=True, paced=False,
                               attack=lambda relay, svc: on.set())
    assert code == 0, err[-3000:]
    assert s["ran_to_end"] and s["sim_s"] == pytest.approx(6.0, abs=0.002) and s["offboard_reentries"] == 0
    rejected = s["state_rejected_by_reason"]
    assert rejected.get("clock went back", 0) == 0, rejected
    assert sum(rejected.values()) >= 4000 and relay.injected >= 2000, (rejected, relay.injected)
    assert s["max_abs_position_error_m"]["overall"] < 5.0


def _disarmed_heartbeats(burst: int = 3, period_s: float = 0.05):
    """HEARTBEATs as the vehicle saying disarmed (still in OFFBOARD), ``burst`` at a time, until the flight ends."""
    enc = M.MAVLink(None)

    def attack(relay, svc):
        k = 0
        for _ in range(2000):  # bounded: 100 s at most
            if svc.proc.poll() is not None:
                return
            for _ in range(burst):
                k += 1
                relay.inject(frame(enc.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4,
                                                        M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, int(PX4Mode.OFFBOARD),
                                                        M.MAV_STATE_ACTIVE), 1, 1, k))
            time.sleep(period_s)
    return attack


def test_a_forged_disarmed_heartbeat_does_not_end_the_flight_of_an_armed_vehicle(tmp_path):
    """2e0221c: two HEARTBEATs in a row saying "disarmed", from the vehicle's address, were believed: the flight
    ended as lost ("disarmed in flight") while the vehicle flew on, armed. A disarm is now believed only when no
    HEARTBEAT has said armed for DISARM_QUIET_S: the vehicle's own, at 1 Hz, keep saying it."""
    code, s, err, relay = _fly(tmp_path, 8.0, attack=_disarmed_heartbeats())
    assert code == 0, err[-3000:]
    assert s["ran_to_end"] and s["sim_s"] == pytest.approx(8.0, abs=0.002), s["stop_reason"]
    assert "disarmed in flight" not in err and relay.injected >= 100
    assert s["heartbeats_unconfirmed"] >= 100
