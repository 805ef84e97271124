"""The live command plane on Zenoh (issue 8): ``<prefix>/cmd/{goto,hover,mission,land,abort}`` as queries.

Each query gets exactly one JSON reply: ``{"command": ..., "accepted": true}`` or ``{"command": ..., "accepted":
false, "reason": "..."}``. Zenoh calls the queryable on its own thread; the callback only checks the payload's shape
and queues the command, and the flight loop applies it between two control steps (:meth:`CommandPlane.poll`), so
the reference is never changed under the controller's feet. Payloads (JSON objects):

======================  =========================================================================================
key                     payload
======================  =========================================================================================
``cmd/goto``            ``{"position_m": [x, y, z]}``: fly there (mission frame: relative to the mission origin,
                        paper frame, z up) and hover; smooth from the running reference
``cmd/hover``           ``{}``: stop smoothly where the reference is and hover
``cmd/mission``         ``{"name": "figure8"}`` or ``{"toml": "<a mission file's text>"}``: fly that mission from
                        where the reference is
``cmd/land``            ``{}``: hand the vehicle to the autopilot's LAND
``cmd/abort``           ``{}``: stop flying and hand the vehicle to the autopilot's hold
======================  =========================================================================================

Every payload is hostile until checked: at most ``MAX_PAYLOAD_BYTES``, a JSON object, only the keys above, finite
numbers. The queue is bounded; a command that finds it full is refused ("busy"). The plane is off unless the service
is started with ``--accept-commands``: Zenoh on loopback has no authentication of its own (configure Zenoh access
control before exposing it beyond the machine).
"""

from __future__ import annotations

import collections
import json
import math
import queue
from dataclasses import dataclass, field
from typing import Callable

__all__ = ["Command", "CommandPlane", "parse_command", "COMMANDS", "MAX_PAYLOAD_BYTES"]

COMMANDS = ("goto", "hover", "mission", "land", "abort")
MAX_PAYLOAD_BYTES = 65536  # a mission file is a few kB; anything larger is not a command
MAX_QUEUED = 8  # commands waiting for the flight loop; more are refused as busy
MAX_PER_POLL = 2  # applied per control step at most, so a burst cannot stall the loop
MAX_LOG = 200  # lines of the command log kept
_KEYS = {"goto": {"position_m"}, "hover": set(), "mission": {"name", "toml"}, "land": set(), "abort": set()}


@dataclass
class Command:
    """One checked command; ``args`` has only the keys of its kind, with their values checked."""

    kind: str
    args: dict = field(default_factory=dict)


def parse_command(kind: str, payload: bytes | None) -> Command:
    """The command ``kind`` with ``payload``, checked; ValueError with the reason otherwise."""
    if kind not in COMMANDS:
        raise ValueError(f"unknown command {kind!r}; known: {', '.join(COMMANDS)}")
    raw = payload or b"{}"
    if len(raw) > MAX_PAYLOAD_BYTES:
        raise ValueError(f"payload of {len(raw)} bytes is larger than {MAX_PAYLOAD_BYTES}")
    try:
        args = json.loads(raw.decode("utf-8")) if raw.strip() else {}
    except (UnicodeDecodeError, ValueError) as exc:
        raise ValueError(f"payload is not JSON: {exc}") from None
    if not isinstance(args, dict):
        raise ValueError("payload must be a JSON object")
    unknown = set(args) - _KEYS[kind]
    if unknown:
        raise ValueError(f"unknown key(s) {', '.join(sorted(unknown))} for {kind}")
    if kind == "goto":
        p = args.get("position_m")
        if not (isinstance(p, list) and len(p) == 3 and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                            and math.isfinite(v) for v in p)):
            raise ValueError("goto needs position_m: three finite numbers [x, y, z] (m)")
        args = {"position_m": tuple(float(v) for v in p)}
    if kind == "mission":
        given = [k for k in ("name", "toml") if k in args]
        if len(given) != 1 or not isinstance(args[given[0]], str) or not args[given[0]].strip():
            raise ValueError("mission needs exactly one of name (a built-in mission) or toml (a mission file's text)")
    return Command(kind, args)


def _reply_bytes(kind: str, accepted: bool, reason: str = "") -> bytes:
    body = {"command": kind, "accepted": accepted}
    if reason:
        body["reason"] = reason
    return json.dumps(body).encode()


class CommandPlane:
    """Queryables under ``<prefix>/cmd/``, a bounded queue, and the replies. ``poll(apply)`` runs in the flight
    loop: ``apply(command) -> str | None`` changes what is flown and returns None, or returns why it refused."""

    def __init__(self, session, prefix: str):
        self.prefix = prefix
        self.queue: queue.Queue = queue.Queue(maxsize=MAX_QUEUED)
        self.received = self.refused = self.accepted = 0
        # what was asked and what came of it, for the run's messages (the last MAX_LOG: queries come from the network)
        self.log: collections.deque[str] = collections.deque(maxlen=MAX_LOG)
        self._queryables = [session.declare_queryable(f"{prefix}/cmd/{kind}", self._on_query(kind))
                            for kind in COMMANDS]

    def _on_query(self, kind: str) -> Callable:
        key = f"{self.prefix}/cmd/{kind}"

        def on_query(query) -> None:  # on a Zenoh thread: check and queue, never block
            self.received += 1
            try:
                cmd = parse_command(kind, query.payload.to_bytes() if query.payload is not None else None)
                self.queue.put_nowait((cmd, query))
            except ValueError as exc:
                self._answer(query, key, kind, False, str(exc))
            except queue.Full:
                self._answer(query, key, kind, False, "busy: commands are queued faster than they are applied")
        return on_query

    def _answer(self, query, key: str, kind: str, accepted: bool, reason: str = "") -> None:
        if accepted:
            self.accepted += 1
        else:
            self.refused += 1
        self.log.append(f"cmd/{kind}: {'accepted' if accepted else 'refused: ' + reason}")
        try:
            query.reply(key, _reply_bytes(kind, accepted, reason))
        finally:
            query.drop()

    def poll(self, apply: Callable[[Command], str | None]) -> list[Command]:
        """Apply up to MAX_PER_POLL queued commands; returns the accepted ones."""
        done = []
        for _ in range(MAX_PER_POLL):
            try:
                cmd, query = self.queue.get_nowait()
            except queue.Empty:
                break
            try:
                reason = apply(cmd)
            except ValueError as exc:  # a mission file that does not load, a plan the limits refuse
                reason = str(exc)
            self._answer(query, f"{self.prefix}/cmd/{cmd.kind}", cmd.kind, reason is None, reason or "")
            if reason is None:
                done.append(cmd)
        return done

    def close(self) -> None:
        """Refuse what is still queued (the flight is over) and undeclare the queryables."""
        while True:
            try:
                cmd, query = self.queue.get_nowait()
            except queue.Empty:
                break
            self._answer(query, f"{self.prefix}/cmd/{cmd.kind}", cmd.kind, False, "the flight has ended")
        for q in self._queryables:
            try:
                q.undeclare()
            except Exception:  # a closing session: nothing left to undeclare
                pass
