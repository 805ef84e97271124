"""The live command plane on Zenoh: ``<prefix>/cmd/{goto,hover,mission,land,abort}`` as queries.

A command is a GET on its **exact** key **with a payload**: a read, whether a wildcard one such as
``ssnn_appc/**`` or ``.../cmd/*`` or one on the exact key without a payload, never runs one. Zenoh hands a queryable
every query whose key expression intersects its key, so the callback compares the query's key expression with the
command's key, character for character: a wildcard read is not answered at all (it is counted), and an exact read
without a payload is answered with a refusal. Each command gets exactly one JSON reply: ``{"command": ...,
"accepted": true}`` or ``{"command": ..., "accepted": false, "reason": "..."}``. Zenoh calls the queryable on its own
thread; the callback only checks the payload and queues the command, and the flight loop applies it between two
control steps (:meth:`CommandPlane.poll`), so the reference is never changed under the controller's feet. Payloads
(JSON objects):

======================  =========================================================================================
key                     payload
======================  =========================================================================================
``cmd/goto``            ``{"position_m": [x, y, z]}``: fly there (mission frame: relative to the mission origin,
                        paper frame, z up) and hover; smooth from the running reference
``cmd/hover``           ``{}``: stop smoothly where the reference is and hover
``cmd/mission``         ``{"name": "figure8"}`` or ``{"toml": "<a mission file's text>"}``: fly that mission from
                        where the reference is (the run keeps the tracking tolerance it started with: a
                        ``tracked_max_error_m`` sent this way does not change how the run is judged)
``cmd/land``            ``{}``: hand the vehicle to the autopilot's LAND
``cmd/abort``           ``{}``: stop flying and hand the vehicle to the autopilot's hold
======================  =========================================================================================

Every payload is hostile until checked (:mod:`.payload`): at most ``MAX_PAYLOAD_BYTES``, nested at most 4 deep
(a mission's TOML 8), checked before it is parsed; a JSON object with only the keys above; every number finite and
within a sane magnitude (the mission's bounds, :mod:`offboard.mission.segments`), and a goto or mission within the
geofence (the flight loop's check). A mission from the network has at most ``MAX_SEGMENTS`` segments and no endless
hover (``cmd/hover`` is the endless hover). The queue is bounded; a command that finds it full is refused ("busy").
An internal error while checking or applying a command refuses that command and never ends the flight. The plane
is off unless the service is started with ``--accept-commands``; the default session authenticates nobody: beyond
the machine use the secure configs (``configs/zenoh-*-secure.json5``: TLS, a password per session, Zenoh's access
control by role; docs/zenoh-security.md).
"""

from __future__ import annotations

import collections
import json
import math
import queue
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..config import ConfigError, coerce_value
from ..mission import Hover, Mission, mission_from_dict
from ..mission.segments import MAX_COORDINATE_M
from .payload import json_object, toml_table

__all__ = ["Command", "CommandPlane", "parse_command", "check_network_mission", "COMMANDS", "MAX_PAYLOAD_BYTES"]

COMMANDS = ("goto", "hover", "mission", "land", "abort")
MAX_PAYLOAD_BYTES = 65536  # a mission file is a few kB; anything larger is not a command
MAX_QUEUED = 8  # commands waiting for the flight loop; more are refused as busy
MAX_PER_POLL = 2  # applied per control step at most, so a burst cannot stall the loop
MAX_LOG = 200  # lines of the command log kept
MAX_SEGMENTS = 64  # OURS: segments of a mission sent as a command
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
    if not payload:
        raise ValueError("a command takes a JSON object payload (e.g. {}); a read without one runs nothing")
    args = json_object(payload, MAX_PAYLOAD_BYTES)
    unknown = set(args) - _KEYS[kind]
    if unknown:
        raise ValueError(f"unknown key(s) {', '.join(sorted(unknown))} for {kind}")
    if kind == "goto":
        try:  # the config loader's one coercer; the refusal in the command plane's own words
            p = coerce_value(args.get("position_m"), np.ndarray, "position_m", 3)
        except ConfigError:
            raise ValueError("goto needs position_m: three finite numbers [x, y, z] (m)") from None
        if not all(abs(v) <= MAX_COORDINATE_M for v in p):
            raise ValueError(f"goto position_m must be within {MAX_COORDINATE_M:g} m of the origin on every axis")
        args = {"position_m": tuple(float(v) for v in p)}
    if kind == "mission":
        given = [k for k in ("name", "toml") if k in args]
        if len(given) != 1 or not isinstance(args[given[0]], str) or not args[given[0]].strip():
            raise ValueError("mission needs exactly one of name (a built-in mission) or toml (a mission file's text)")
        if "toml" in args:
            check_network_mission(args["toml"])
    return Command(kind, args)


def describe_command(cmd: Command) -> str:
    """What an accepted command changes, as the log says it: the goto's target, the mission's name."""
    if cmd.kind == "goto":
        return "to ({:g}, {:g}, {:g}) m from the mission origin".format(*cmd.args["position_m"])
    if cmd.kind == "mission":
        return f"built-in {cmd.args['name']}" if "name" in cmd.args else "a mission file's text"
    return ""


def check_network_mission(text: str) -> Mission:
    """A mission file's text from the network, checked as the flight loop will load it (bounded first), plus the
    network's own rules: at most MAX_SEGMENTS segments, no endless hover. ValueError with the reason."""
    mission = mission_from_dict(toml_table(text, "mission"), "cmd/mission")
    if len(mission.segments) > MAX_SEGMENTS:
        raise ValueError(f"mission has {len(mission.segments)} segments, more than {MAX_SEGMENTS}")
    for i, seg in enumerate(mission.segments, start=1):
        if isinstance(seg, Hover) and not math.isfinite(seg.duration_s):
            raise ValueError(f"cmd/mission: [[segment]] {i} (hover) duration_s: must be finite over the network "
                             "(cmd/hover is the endless hover)")
    return mission


def _reply_bytes(kind: str, accepted: bool, reason: str = "") -> bytes:
    body = {"command": kind, "accepted": accepted}
    if reason:
        body["reason"] = reason
    return json.dumps(body).encode()


class CommandPlane:
    """Queryables under ``<prefix>/cmd/``, a bounded queue, and the replies. ``poll(apply)`` runs in the flight
    loop: ``apply(command) -> str | None`` changes what is flown and returns None, or returns why it refused.
    ``say``: where each outcome is told (the service's console), besides the bounded :attr:`log`."""

    def __init__(self, session, prefix: str, say: Callable[[str], None] | None = None):
        self.prefix = prefix
        self.say = say
        self.queue: queue.Queue = queue.Queue(maxsize=MAX_QUEUED)
        self.received = self.refused = self.accepted = 0
        self.reads_ignored = 0  # queries that were not on a command's exact key (wildcard reads): not run
        # what was asked and what came of it, for the run's messages (the last MAX_LOG: queries come from the network)
        self.log: collections.deque[str] = collections.deque(maxlen=MAX_LOG)
        self._queryables = [session.declare_queryable(f"{prefix}/cmd/{kind}", self._on_query(kind))
                            for kind in COMMANDS]

    def report(self) -> dict:
        """What the plane got (for summary.json): counts and the last lines of the log."""
        return {"received": self.received, "accepted": self.accepted, "refused": self.refused,
                "reads_ignored": self.reads_ignored, "log": list(self.log)[-50:]}

    def _on_query(self, kind: str) -> Callable:
        key = f"{self.prefix}/cmd/{kind}"

        def on_query(query) -> None:  # on a Zenoh thread: check and queue, never block, never raise
            try:
                if str(query.key_expr) != key:  # a wildcard read that reached this queryable: never a command
                    self.reads_ignored += 1
                    query.drop()
                    return
                self.received += 1
                self._check_and_queue(kind, key, query)
            except Exception as exc:  # a bug here must not kill Zenoh's thread: refuse this command, say what
                self._answer(query, key, kind, False, f"internal error: {type(exc).__name__}: {exc}")
        return on_query

    def _check_and_queue(self, kind: str, key: str, query) -> None:
        try:
            cmd = parse_command(kind, query.payload.to_bytes() if query.payload is not None else None)
            self.queue.put_nowait((cmd, query))
        except ValueError as exc:
            self._answer(query, key, kind, False, str(exc))
        except queue.Full:
            self._answer(query, key, kind, False, "busy: commands are queued faster than they are applied")

    def _answer(self, query, key: str, kind: str, accepted: bool, reason: str = "", detail: str = "") -> None:
        """Count, log and reply; ``detail``: what an accepted command changes (logged, not replied)."""
        if accepted:
            self.accepted += 1
        else:
            self.refused += 1
        line = f"cmd/{kind}: " + (("accepted" + (f", {kind} {detail}" if detail else "")) if accepted else
                                  "refused: " + reason)
        self.log.append(line)
        if self.say is not None:
            self.say("zenoh " + line)
        try:
            query.reply(key, _reply_bytes(kind, accepted, reason))
        except Exception:  # the asker is gone, or the session closes: the command's outcome stands
            pass
        finally:
            try:
                query.drop()
            except Exception:
                pass

    def poll(self, apply: Callable[[Command], str | None]) -> list[Command]:
        """Apply up to MAX_PER_POLL queued commands; returns the accepted ones. A command whose ``apply`` raises is
        refused with the error: the flight goes on."""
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
            except Exception as exc:  # a bug in applying this command: refuse it, never end the flight for it
                reason = f"internal error: {type(exc).__name__}: {exc} (the command was not applied)"
            self._answer(query, f"{self.prefix}/cmd/{cmd.kind}", cmd.kind, reason is None, reason or "",
                         describe_command(cmd) if reason is None else "")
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
