"""UDP transport with pymavlink framing and MAVLink 2 signing (no hand-written framing or CRC).

One socket, bound to ``bind`` (loopback by default). It always sends to ``target`` (the port the operator named,
where PX4 sends until it learns a peer), and to every live *peer*. Every datagram is parsed on its own, so a
truncated or garbage datagram cannot corrupt the next one. With a signing key, outgoing packets are signed and
incoming commands and setpoints (:data:`offboard.mavlink.protocol.GUARDED_MESSAGE_IDS`) must carry a good signature;
the rest (HEARTBEAT, TIMESYNC, parameter reads) may be unsigned, as telemetry is harmless. The signature check is the
shared HMAC-first one of :mod:`offboard.mavlink.signing`; its stream timestamps persist in a
:class:`~offboard.mavlink.signing.SigningState` file when one is given.

Peers (telemetry theft): the target, and the ``peers`` the operator names (``--peer``), always get
the streams. Besides them, a peer must meet a rule a stranger cannot meet. On an **unsigned** link there is none:
any program on the machine can send from a port of its own and continue its own MAVLink stream (at 2e0221c 400 such
strangers filled the 8 peer slots and slowed the loop by 46 %), so nobody else is ever a peer and a stranger gets
nothing back, whatever it sends. With **signing**, a sender becomes a peer on its second datagram that holds a
well-signed message and continues the first one's stream (same ids, the sequence number moved on) within
``PEER_TIMEOUT_S``: only a holder of the key can. Peers expire ``PEER_TIMEOUT_S`` after they were last heard; the
table holds at most ``MAX_PEERS``, and a newcomer finds no room rather than evicting a live peer, so nobody can push
the vehicle's pilot (or the target) off its telemetry. The destinations are a cached list, rebuilt only when the
table changes.
"""

from __future__ import annotations

import select
import socket
import struct
import time
from dataclasses import dataclass
from pathlib import Path

from offboard.mavlink.fastpath import FrameDecoder, FramePacker
from offboard.mavlink.protocol import M as mavlink2
from offboard.mavlink.protocol import GUARDED_MESSAGE_IDS
from offboard.mavlink.signing import SigningState, harden, signing_timestamp_now, vehicle_allows_unsigned
from offboard.mavlink.udp import DONTWAIT, EMPTY, UNBOUNDED, BoundedRecv

from .faults import FaultInjector
from .lean import STATE_PAIR_CLASSES, FieldPacker, SetpointDecoder

__all__ = ["UdpLink", "LinkSigning", "datagrams"]

MAX_DATAGRAMS_PER_POLL = 512  # bound on one poll's receive loop
# OURS: messages queued together go out in one datagram of at most this many bytes (PX4 also packs several
# messages per UDP datagram); 1200 stays under any path MTU.
MAX_DATAGRAM_BYTES = 1200
# OURS: peers heard within this long get the streams; at most MAX_PEERS of them, and MAX_CANDIDATES senders heard
# once are remembered (the oldest forgotten first)
PEER_TIMEOUT_S = 5.0
MAX_PEERS = 8
MAX_CANDIDATES = 1024
PRUNE_EVERY_S = 0.5
SEQ_ADVANCE_MAX = 64  # a candidate's next datagram continues its stream: sequence number 1..64 on (loss allowed)
# signed messages whose acceptance is saved to the signing state at once (a replayed command is the danger; the
# setpoint stream is saved with the periodic save)
SETPOINT_IDS = frozenset({mavlink2.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET,
                          mavlink2.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET})
URGENT_SAVE_IDS = GUARDED_MESSAGE_IDS - SETPOINT_IDS
# OURS: the signing state is saved this often (s) while signed traffic flows, and within this long (s) of a command
SIGNING_STATE_SAVE_S = 1.0
PACK_ERRORS = (struct.error, OverflowError, ValueError, TypeError)  # a field that does not fit its wire type
SIGNING_STATE_URGENT_S = 0.2
# what a client sends every step, decoded on the lean path when a datagram holds nothing else (never with
# signing on: then every datagram goes through pymavlink and the HMAC-first check)
LEAN_IDS = tuple(SETPOINT_IDS) + (mavlink2.MAVLINK_MSG_ID_HEARTBEAT,)


def datagrams(frames: list) -> list[bytes]:
    """``frames`` (bytes-like, in order) as the datagrams that carry them: each frame appended to the current
    datagram while that stays within MAX_DATAGRAM_BYTES, else starting the next one (a longer frame goes alone).
    The usual case, everything in one datagram, is one join."""
    joined = b"".join(frames)
    if len(joined) <= MAX_DATAGRAM_BYTES:
        return [joined]
    out: list[bytes] = []
    batch = bytearray()
    for data in frames:
        if batch and len(batch) + len(data) > MAX_DATAGRAM_BYTES:
            out.append(bytes(batch))
            batch.clear()
        batch.extend(data)
    out.append(bytes(batch))
    return out


@dataclass(frozen=True)
class LinkSigning:
    """MAVLink 2 signing of the link: its key and where its streams' timestamps persist."""

    key: bytes  # 32 bytes
    state_path: Path | None = None  # the signing state file (no replay after a restart); None: not kept


class UdpLink:
    def __init__(self, bind=("127.0.0.1", 0), target=("127.0.0.1", 14550), sysid: int = 1, compid: int = 1,
                 signing: LinkSigning | None = None, faults: FaultInjector | None = None, log=None, peers=()):
        signing_key = signing.key if signing is not None else None
        signing_state_path = signing.state_path if signing is not None else None
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(tuple(bind))
        # blocking, so that lockstep's wait and read can be one recvfrom bounded by SO_RCVTIMEO (_receive_one); every
        # other read and every send passes MSG_DONTWAIT, as on a non-blocking socket
        self.sock.setblocking(True)
        self._bounded = BoundedRecv(self.sock)
        self.local_address = self.sock.getsockname()
        poller = select.poll()
        poller.register(self.sock, select.POLLIN)
        self._queued = poller.poll  # _queued(0): a non-empty list while a datagram (or an error) is queued
        self.target = (target[0], int(target[1]))
        self.peer = self.target  # the latest peer (the target until one speaks)
        # every peer heard within PEER_TIMEOUT_S gets the streams, so a GCS and an offboard program can share
        # the vehicle (as PX4's GCS and API links do on their two ports)
        self.peers: dict[tuple[str, int], float] = {}  # address -> last heard (monotonic s)
        # the operator's own peers (--peer): sent to like the target, never expire
        self.fixed_peers = tuple(dict.fromkeys((h, int(p)) for h, p in peers if (h, int(p)) != self.target))
        # heard once: (address, sysid, compid) -> (when, MAVLink sequence number)
        self._candidates: dict[tuple, tuple[float, int]] = {}
        self._dests: list = [self.target, *self.fixed_peers]
        self._next_prune = 0.0
        self.faults = faults if faults is not None and faults.active else None
        self._log = log or (lambda text: None)
        self.mav = mavlink2.MAVLink(self, sysid, compid)
        harden(self.mav)
        self.mav.robust_parsing = True
        self.lean = FrameDecoder(self.mav, LEAN_IDS)
        self.lean_setpoint = SetpointDecoder(self.mav)  # a datagram of one setpoint: no pymavlink object (lean.py)
        self.packer = FramePacker(self.mav)  # pymavlink's bytes (and, signed, pymavlink's packing)
        self.field_packer = FieldPacker(self.mav, self.packer)
        self.signing = signing_key is not None
        self.counters = {"datagrams_in": 0, "datagrams_out": 0, "bad_datagrams": 0, "signature_rejected": 0,
                         "send_errors": 0, "unpackable_messages": 0, "unknown_messages": 0, "peers_admitted": 0,
                         "peers_expired": 0, "peers_refused": 0}
        self.rejected_by_id: dict[int, int] = {}
        self.new_rejections = 0  # signature rejections since the last take_new_rejections (read it to skip the call)
        if signing_key is not None:
            if len(signing_key) != 32:
                raise ValueError("a MAVLink signing key is 32 bytes")
            s = self.mav.signing
            s.secret_key = bytes(signing_key)
            s.sign_outgoing = True
            s.link_id = 0
            s.timestamp = signing_timestamp_now()
            s.allow_unsigned_callback = self._allow_unsigned
        # no replay after a restart: the signing streams persist in a state file (checked writable now)
        self.signing_state = None
        self.state_dirty = False  # a signed stream moved since the last save
        self.state_urgent = False  # ... by a command: save soon
        self._next_save = self._next_urgent_save = 0.0
        if self.signing and signing_state_path is not None:
            self.signing_state = SigningState(signing_state_path, signing_key)
            self.signing_state.check_writable()
            restored = self.signing_state.restore(s)
            if restored:
                self._log(f"signing: {restored} stream timestamps restored from {self.signing_state.path}")

    # --------------------------------------------------------------------------------------------------- signing
    def _allow_unsigned(self, mav, msg_id: int) -> bool:
        """Called for unsigned and badly signed packets: commands and setpoints are refused (and counted)."""
        if not vehicle_allows_unsigned(msg_id):
            self.rejected_by_id[msg_id] = self.rejected_by_id.get(msg_id, 0) + 1
            return False
        return True

    def take_new_rejections(self) -> int:
        n, self.new_rejections = self.new_rejections, 0
        return n

    # ---------------------------------------------------------------------------------------------------- output
    def write(self, buf) -> None:
        """pymavlink's MAVLink.send() calls this with a framed (and, if signing, signed) packet: one datagram."""
        self._emit(bytes(buf))

    PEER_TIMEOUT_S = PEER_TIMEOUT_S

    def _destinations(self):
        now = time.monotonic()
        if now >= self._next_prune:
            self._prune(now)
        return self._dests

    def _prune(self, now: float) -> None:
        self._next_prune = now + PRUNE_EVERY_S
        expired = [a for a, t in self.peers.items() if now - t > self.PEER_TIMEOUT_S]
        for a in expired:
            del self.peers[a]
        self.counters["peers_expired"] += len(expired)
        for a in [a for a, (t, _) in self._candidates.items() if now - t > self.PEER_TIMEOUT_S]:
            del self._candidates[a]
        if expired:
            self._rebuild_destinations()

    def _rebuild_destinations(self) -> None:
        fixed = (self.target, *self.fixed_peers)
        self._dests = list(fixed) + [a for a in self.peers if a not in fixed]

    def _heard(self, addr, msg, now: float) -> None:
        """A datagram from ``addr`` held a valid (with signing: well-signed) message, ``msg`` its first. The sender
        becomes a peer when a later datagram continues its MAVLink stream: same sysid and compid, sequence number 1
        to SEQ_ADVANCE_MAX further on. A one-shot sender (or a copy of one datagram, or another one-shot sender that
        the kernel happened to give the same port) never does."""
        addr = (addr[0], addr[1])
        self.peer = addr
        if not self.signing:  # no rule a stranger cannot meet: the target and --peer only (module docstring)
            return
        if addr in self.peers:
            self.peers[addr] = now
            return
        key = (addr, msg.get_srcSystem(), msg.get_srcComponent())
        seq = msg.get_seq()
        first = self._candidates.pop(key, None)
        if first is None or now - first[0] > self.PEER_TIMEOUT_S or not 1 <= (seq - first[1]) % 256 <= SEQ_ADVANCE_MAX:
            if len(self._candidates) >= MAX_CANDIDATES:
                self._candidates.pop(next(iter(self._candidates)))
            self._candidates[key] = (now, seq)
            return
        if len(self.peers) >= MAX_PEERS:
            self._prune(now)
        if len(self.peers) >= MAX_PEERS:
            self.counters["peers_refused"] += 1
            self._candidates[key] = (now, seq)  # stays a candidate; may get in when a place is free
            return
        self.peers[addr] = now
        self.counters["peers_admitted"] += 1
        self._rebuild_destinations()

    def _emit(self, data: bytes) -> None:
        destinations = self._destinations()
        if self.faults is None:  # (every lockstep step: _sendto's body, inline, with its method bound once)
            sendto, counters = self.sock.sendto, self.counters
            for peer in destinations:
                try:
                    sendto(data, DONTWAIT, peer)
                    counters["datagrams_out"] += 1
                except OSError:  # as in _sendto
                    counters["send_errors"] += 1
            return
        for peer in destinations:
            for d, a in self.faults.apply("out", data, peer, time.monotonic()):
                self._sendto(d, a)

    def spin(self, spin_s: float) -> None:
        """From now on a bounded read spins up to ``spin_s`` before it sleeps (``--lockstep-spin-us``;
        :class:`offboard.mavlink.udp.BoundedRecv`)."""
        self._bounded.spin_s = max(0.0, float(spin_s))

    def _sendto(self, data: bytes, addr) -> None:
        try:
            self.sock.sendto(data, DONTWAIT, addr)
            self.counters["datagrams_out"] += 1
        except OSError:  # e.g. ECONNREFUSED after an ICMP port-unreachable: nobody listening yet
            self.counters["send_errors"] += 1

    def send(self, msg) -> None:
        self.send_many([msg])

    def send_many(self, msgs, fields=()) -> None:
        """Frame ``msgs``, then the ``fields`` pairs (message class, its constructor's arguments: packed without
        building the message), and send them packed into as few datagrams as fit MAX_DATAGRAM_BYTES. A message that
        cannot be packed (a field out of its wire type's range: a bug upstream, which the builders guard against)
        is dropped, counted and logged, never raised. The bytes are pymavlink's (``FramePacker``)."""
        frames = []
        packer = self.packer
        for m in msgs:
            try:
                frames.append(packer.pack_message(m))
            except PACK_ERRORS as exc:
                self._unpackable(m.get_type(), exc)
        if fields:
            pack_fields = self.field_packer.pack
            for cls, args in fields:
                try:
                    frames.append(pack_fields(cls, args))
                except PACK_ERRORS as exc:
                    self._unpackable(cls.msgname, exc)
        if frames:
            joined = b"".join(frames)  # (the usual case, one datagram: datagrams() would join them the same way)
            if len(joined) <= MAX_DATAGRAM_BYTES:
                self._emit(joined)
                return
            for data in datagrams(frames):
                self._emit(data)

    def send_state(self, msgs, attitude, position) -> None:
        """:meth:`send_many` of ``msgs`` and the lockstep state frame (ATTITUDE's and LOCAL_POSITION_NED's fields):
        with nothing else queued, the frame packed in one go (``FieldPacker.pack_state_pair``; the same bytes)."""
        if not msgs:
            data = self.field_packer.pack_state_pair(attitude, position)
            if data is not None:
                self._emit(data)
                return
        att, lpn = STATE_PAIR_CLASSES
        self.send_many(msgs, ((att, attitude), (lpn, position)))

    def _unpackable(self, name: str, exc: Exception) -> None:
        self.counters["unpackable_messages"] += 1
        self._log(f"internal: {name} not sent, a field does not fit its type: {exc}")

    # ----------------------------------------------------------------------------------------------------- input
    def next_fault_release(self) -> float | None:
        return self.faults.next_release() if self.faults is not None else None

    def poll(self, timeout_s: float, max_datagrams: int = MAX_DATAGRAMS_PER_POLL) -> list:
        """Wait up to ``timeout_s`` for datagrams; return the decoded, accepted messages of at most
        ``max_datagrams`` of them (lockstep reads one at a time: no syscall to ask whether another is queued; the
        next poll finds it at once)."""
        if max_datagrams == 1 and self.faults is None and timeout_s >= 0.001:
            got = self._receive_one(timeout_s)
            if got is not None:
                return got
        out: list = []
        release = self.next_fault_release()
        if release is not None:
            timeout_s = min(timeout_s, release - time.monotonic())
        ready = self._wait(timeout_s)
        if ready:
            now = time.monotonic()
            queued = self._queued
            for i in range(min(max_datagrams, MAX_DATAGRAMS_PER_POLL)):
                try:
                    data, addr = self.sock.recvfrom(65535, DONTWAIT)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:  # ICMP errors surface here on Linux; ignore and keep reading
                    continue
                if self.faults is not None:
                    for d, a in self.faults.apply("in", data, addr, now):
                        out.extend(self._parse(d, a))
                else:
                    out.extend(self._parse(data, addr))
                if i + 1 >= max_datagrams or not queued(0):  # (a poll object: cheaper than the EAGAIN exception)
                    break
        if self.faults is not None:
            for direction, d, a in self.faults.due(time.monotonic()):
                if direction == "in":
                    out.extend(self._parse(d, a))
                else:
                    self._sendto(d, a)
        return out

    def _receive_one(self, timeout_s: float) -> list | None:
        """One datagram within ``timeout_s``, waited for and read by one blocking recvfrom bounded by SO_RCVTIMEO
        (:class:`offboard.mavlink.udp.BoundedRecv`): its messages, [] if none came, None if the wait cannot be bounded
        as asked (the caller waits its usual way). No faults here (their release times are :meth:`poll`'s)."""
        got = self._bounded.recv(timeout_s)
        if got is UNBOUNDED:
            return None
        if got is EMPTY:
            return []
        return self._parse(got[0], got[1])

    def _wait(self, timeout_s: float) -> bool:
        """Whether a datagram (or an error) is queued, waiting at most ``timeout_s`` for one. A poll object in whole
        milliseconds, rounded down (cheaper than select's lists; an early return only means the caller asks again
        for the rest), select below a millisecond."""
        try:
            if timeout_s >= 0.001:
                return bool(self._queued(int(min(timeout_s, 3600.0) * 1000.0)))
            if timeout_s <= 0.0:
                return bool(self._queued(0))
            return bool(select.select([self.sock], [], [], timeout_s)[0])
        except (InterruptedError, ValueError, OverflowError):
            return False

    def _parse(self, data: bytes, addr) -> list:
        self.counters["datagrams_in"] += 1
        m = self.lean_setpoint.decode(data)  # None unless the datagram is one good unsigned setpoint frame
        if m is not None:
            self._heard(addr, m, time.monotonic())
            return [m]
        good = self.lean.decode(data)  # None unless pymavlink would accept the whole datagram as it is
        if good is not None:
            self._heard(addr, good[0], time.monotonic())
            return good
        mav = self.mav
        # parse each datagram on its own: drop whatever a previous bad datagram left in the parser
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
        try:
            msgs = mav.parse_buffer(data) or []
        except Exception:  # robust_parsing turns framing errors into BAD_DATA; anything else is garbage too
            self.counters["bad_datagrams"] += 1
            return []
        good = []
        for m in msgs:
            if isinstance(m, mavlink2.MAVLink_unknown):  # an id we have no definition of: neither CRC nor
                self.counters["unknown_messages"] += 1  # signature could be checked, so it is garbage too
                continue
            if m.get_type() == "BAD_DATA":
                if "signature" in str(getattr(m, "reason", "")).lower():
                    self.counters["signature_rejected"] += 1
                    self.new_rejections += 1
                else:
                    self.counters["bad_datagrams"] += 1
                continue
            good.append(m)
        # a leftover partial packet (truncated datagram) is garbage as well
        if mav.buf_len() > 0:
            self.counters["bad_datagrams"] += 1
        if good and addr != self.target and (addr[0], addr[1]) not in self.peers and \
                (addr[0], addr[1]) not in self.fixed_peers:
            for m in good:  # (the autopilot refuses a stranger's stream requests: commands.stream_request_problem)
                m._stranger = True
        if good:
            if not self.signing:
                self._heard(addr, good[0], time.monotonic())
            else:
                signed = [m for m in good if getattr(m, "_signed", False)]
                if signed:
                    self._heard(addr, signed[0], time.monotonic())
                    self.state_dirty = True
                    if any(m.get_msgId() in URGENT_SAVE_IDS for m in signed):
                        self.state_urgent = True
        return good

    # --------------------------------------------------------------------------------------------- signing state
    def save_signing_state(self, force: bool = False) -> None:
        """Persist the signing streams if they moved: every SIGNING_STATE_SAVE_S, within SIGNING_STATE_URGENT_S of a
        signed command, and when ``force``d (on exit). The bridge calls this once per loop. A failed write is
        logged; the next call tries again."""
        if self.signing_state is None or not (self.state_dirty or self.state_urgent):
            return
        now = time.monotonic()
        if not (force or now >= self._next_save or (self.state_urgent and now >= self._next_urgent_save)):
            return
        self._next_save, self._next_urgent_save = now + SIGNING_STATE_SAVE_S, now + SIGNING_STATE_URGENT_S
        try:
            self.signing_state.save(self.mav.signing)
            self.state_dirty = self.state_urgent = False
        except OSError as exc:
            self._log(f"signing: cannot save the stream timestamps to {self.signing_state.path}: "
                      f"{exc.strerror or exc}")

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass
