"""simbridge on an unsigned link, second round (issue 23, item 8): every vehicle a separate ``python -m simbridge``
process on loopback, driven with plain pymavlink; every loop bounded in count and time. Each test broke simbridge at
2e0221c; each says what it did then.

* The streams a client cannot switch off: a fuzzed SET_MESSAGE_INTERVAL switched the HEARTBEAT off (and a
  stranger's switched off the ATTITUDE its client flies on).
* Peers only by a rule a stranger cannot meet: a stranger that advanced its sequence number took one of the 8 peer
  slots and the telemetry, and 400 of them slowed the loop.
"""

from __future__ import annotations

import random
import socket
import time

import pytest

from simbridge.testing import SimbridgeProcess

from pymavlink import mavutil  # noqa: E402

M = mavutil.mavlink
HEARTBEAT, ATTITUDE, LPN = M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED
# what a fuzzer asks of an interval (us): off, slower than 1 Hz up to the int32 limit and beyond, nonsense
HOSTILE_INTERVALS = (-1.0, -2.0, -1e9, 1_100_000.0, 5e6, 6e7, 2e9, 2**31 - 1, 3e9, 3e38, float("nan"), float("inf"))


def _socket(timeout_s: float = 0.05) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(timeout_s)
    return s


def _interval_us(sb, msg_id: int) -> int | None:
    """The interval (us) at which the vehicle says it streams ``msg_id`` (GET_MESSAGE_INTERVAL; None: no answer)."""
    if sb.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, msg_id).result != M.MAV_RESULT_ACCEPTED:
        return None
    answer = sb.recv("MESSAGE_INTERVAL", 3.0, condition=lambda m: m.message_id == msg_id)
    return None if answer is None else answer.interval_us


def _received(sock: socket.socket, limit: int = 10000) -> int:
    n = 0
    sock.setblocking(False)
    for _ in range(limit):
        try:
            sock.recvfrom(65535)
            n += 1
        except OSError:
            break
    return n


@pytest.mark.parametrize("personality", ["px4", "ardupilot"])
def test_a_fuzzed_set_message_interval_cannot_switch_off_the_heartbeat(personality):
    """2e0221c took SET_MESSAGE_INTERVAL(HEARTBEAT, -1) (and any interval up to 35 min) from anyone: the vehicle fell
    silent for every GCS and for the service's watchdog. Now HEARTBEAT is never off nor slower than 1 Hz: each such
    request is DENIED and changes nothing, while a faster rate and the default (0) are still taken."""
    rng = random.Random(23)
    with SimbridgeProcess(["--no-disturbance", "--personality", personality]) as sb:
        results = []
        for _ in range(60):
            us = rng.choice(HOSTILE_INTERVALS)
            ack = sb.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, HEARTBEAT, us)
            results.append((us, None if ack is None else ack.result))
        beats = sb.collect(3.5, {"HEARTBEAT"})
        after_fuzz = _interval_us(sb, HEARTBEAT)
        faster = sb.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, HEARTBEAT, 200_000).result  # 5 Hz
        fast_beats = sb.collect(2.0, {"HEARTBEAT"})
        after_faster = _interval_us(sb, HEARTBEAT)
        default = sb.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, HEARTBEAT, 0).result
        stats = sb.stop()
    assert all(r in (M.MAV_RESULT_DENIED, M.MAV_RESULT_FAILED) for _, r in results), results
    # the rate as the vehicle says it keeps it, not as counted in wall time (that is bench/stream_rates.py's)
    assert len(beats) >= 1 and after_fuzz == 1_000_000, f"{len(beats)} HEARTBEATs after the fuzz; {after_fuzz} us"
    assert faster == M.MAV_RESULT_ACCEPTED and after_faster == 200_000 and len(fast_beats) >= 2
    assert default == M.MAV_RESULT_ACCEPTED
    assert stats["stream_requests_denied"] >= 30 and stats["handler_errors"] == 0


def test_a_stranger_cannot_change_the_streams_its_client_flies_on():
    """2e0221c obeyed a stranger's SET_MESSAGE_INTERVAL(ATTITUDE, -1) and (LOCAL_POSITION_NED, -1): the client's
    state stopped. A real autopilot keeps a stream table per link; simbridge has one for its target and peers, so a
    request from any other address is DENIED. The client itself may still set its own streams (off included)."""
    with SimbridgeProcess(["--no-disturbance"]) as sb:
        vehicle = sb.vehicle_address
        enc = M.MAVLink(None, 250, 190)
        stranger = _socket()
        try:
            for k, (mid, us) in enumerate([(ATTITUDE, -1), (LPN, -1), (ATTITUDE, 1e7), (HEARTBEAT, 5e5)] * 5):
                enc.seq = k
                stranger.sendto(enc.command_long_encode(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mid, us, 0, 0, 0,
                                                        0, 0).pack(enc), vehicle)
            time.sleep(0.3)
            got = sb.collect(1.0, {"ATTITUDE", "LOCAL_POSITION_NED", "COMMAND_ACK"})
        finally:
            stranger.close()
        mine = sb.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, ATTITUDE, -1).result
        after = sb.collect(0.6, {"ATTITUDE"})
        stats = sb.stop()
    kinds = [m.get_type() for m in got]
    assert kinds.count("ATTITUDE") >= 30 and kinds.count("LOCAL_POSITION_NED") >= 30, "the client lost its state"
    acks = [m.result for m in got if m.get_type() == "COMMAND_ACK"]
    assert acks and all(r == M.MAV_RESULT_DENIED for r in acks), acks
    assert mine == M.MAV_RESULT_ACCEPTED and len(after) <= 3, "the client's own request is still its own"
    assert stats["stream_requests_denied"] >= 20


def test_strangers_that_continue_their_stream_get_no_peer_slot_and_nothing_back():
    """2e0221c made a peer of any sender whose second datagram continued its MAVLink stream: 400 strangers doing
    so filled the 8 peer slots, each got every lockstep frame, and the loop slowed by 46 %. On an unsigned link no
    rule tells a stranger from a peer, so now the target (and --peer) alone get the streams: the strangers get
    nothing, no slot is taken, and every frame is one datagram, to the client."""
    frames = 1500
    enc = M.MAVLink(None, 77, 190)
    with SimbridgeProcess(["--lockstep", "--no-disturbance"]) as sb:
        vehicle = sb.vehicle_address
        strangers = [_socket() for _ in range(400)]
        try:
            for seq in (0, 1):
                enc.seq = seq
                hb = enc.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(enc)
                for s in strangers:
                    s.sendto(hb, vehicle)
                time.sleep(0.2)
            mav, lost, t0 = sb.conn.mav, 0, time.monotonic()
            for _ in range(frames):
                mav.set_attitude_target_send(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.0)
                if sb.frame(timeout=2.0) is None:
                    lost += 1
            wall_s = time.monotonic() - t0
            stolen = sum(_received(s) for s in strangers)
        finally:
            for s in strangers:
                s.close()
        stats = sb.stop()
    assert lost == 0 and stats["setpoints_accepted"] == frames
    assert stolen == 0, f"the strangers got {stolen} datagrams"
    assert stats["peers_admitted"] == 0 and stats["peers"] == 0, stats
    # one datagram per frame, plus the wall-clock streams (1 Hz each) and the strangers' HEARTBEAT-time answers
    assert stats["datagrams_out"] <= frames + 20 * stats["wall_time_s"] + 20, stats
    print(f"{frames} frames in {wall_s:.2f} s with 400 strangers")


def test_a_named_peer_gets_the_streams_without_a_word():
    """The operator's way to share the vehicle on an unsigned link (a GCS beside the service): --peer HOST:PORT
    gets every stream, as the target does, without sending anything."""
    gcs = _socket(timeout_s=2.0)
    try:
        port = gcs.getsockname()[1]
        with SimbridgeProcess(["--no-disturbance", "--peer", f"127.0.0.1:{port}"]) as sb:
            assert sb.recv("LOCAL_POSITION_NED", 2.0) is not None
            got = _received_for(gcs, 1.0)
            stats = sb.stop()
    finally:
        gcs.close()
    assert got >= 20, f"the named peer got {got} datagrams in 1 s"
    assert stats["peers_admitted"] == 0


def _received_for(sock: socket.socket, seconds: float) -> int:
    n, end = 0, time.monotonic() + seconds
    sock.settimeout(0.05)
    for _ in range(100000):
        if time.monotonic() >= end:
            break
        try:
            sock.recvfrom(65535)
            n += 1
        except OSError:
            continue
    return n

