"""The Zenoh command plane against a hostile local peer (issue 23, items 3 and 4): a real service in lockstep with
the built-in vehicle, a Zenoh router in the test (loopback TCP, no scouting), every query bounded by its timeout.
Each test here broke the service at 2e0221c; each says what it did then.

* A read is not a command: a wildcard GET (``ssnn_appc/**``, ``.../cmd/**``, ``.../cmd/*``) ran ``hover`` and
  ``abort``, and the flight was aborted. Now only a GET on a command's exact key with a payload runs it.
* Every number bounded, every payload bounded before it is parsed: ``goto [1e308, 1e308, 1e308]`` ended the flight
  ("internal error: OverflowError"), JSON nested 30,000 deep was a RecursionError in Zenoh's thread (no reply), an
  endless hover came in through ``cmd/mission``.
"""

from __future__ import annotations

import json
import socket
import time

import pytest

from service_procs import Proc, ZenohCollector, free_port, wait_for, zenoh_client_config

ENTERED = "armed and in OFFBOARD"
VEHICLE = "uav9"
CMD = f"ssnn_appc/{VEHICLE}/cmd"
KINDS = ("goto", "hover", "mission", "land", "abort")
PACED = "--sim-args=--delay-ms 0.5"  # a lockstep step takes >= 1 ms of wall time: the flight outlasts the queries


class Flight:
    """A paced lockstep hover flight with --accept-commands, and the router the test queries through."""

    def __init__(self, tmp, duration_s: float):
        self.tmp, self.duration_s = tmp, duration_s
        self.tcp = free_port(socket.SOCK_STREAM)

    def __enter__(self) -> "Flight":
        self.router = ZenohCollector(self.tcp)
        args = ["--sim", "--lockstep", "--udp", free_port(), "--output", "torque", "--mission", "hover",
                "--duration", self.duration_s, "--out", self.tmp / "run", "--zenoh-config",
                zenoh_client_config(self.tmp, self.tcp), "--vehicle", VEHICLE, "--accept-commands", PACED]
        self.svc = Proc("offboard", args, self.tmp, "service", timeout_s=300).__enter__()
        assert wait_for(lambda: ENTERED in self.svc.stderr or self.svc.proc.poll() is not None, 120.0), \
            self.svc.stderr[-2000:]
        assert self.svc.proc.poll() is None, self.svc.stderr[-3000:]
        time.sleep(0.5)  # the queryables are declared before offboard entry; the router has heard of them
        return self

    def get(self, selector: str, payload: bytes | None = None, timeout_s: float = 3.0) -> list:
        """Every reply to one GET: (key, decoded JSON or the error)."""
        kw = {} if payload is None else {"payload": payload}
        out = []
        for r in self.router.session.get(selector, timeout=timeout_s, **kw):
            if r.ok is not None:
                out.append((str(r.ok.key_expr), json.loads(r.ok.payload.to_bytes())))
            else:
                out.append(("error", r.err.payload.to_string()))
        return out

    def command(self, kind: str, payload: bytes) -> dict:
        replies = self.get(f"{CMD}/{kind}", payload, timeout_s=10.0)
        assert len(replies) == 1, f"cmd/{kind} with {payload[:60]!r}...: {len(replies)} replies {replies}"
        key, body = replies[0]
        assert key == f"{CMD}/{kind}", replies
        return body

    def finish(self):
        code = self.svc.wait()
        s = json.loads((self.tmp / "run" / "summary.json").read_text())
        return code, s, self.svc.stderr

    def __exit__(self, *exc) -> None:
        try:
            self.svc.__exit__(*exc)
        finally:
            self.router.close()


WILDCARDS = ("**", "ssnn_appc/**", f"ssnn_appc/{VEHICLE}/**", f"{CMD}/**", "ssnn_appc/*/cmd/*", f"{CMD}/*",
             f"{CMD}/abo$*", f"ssnn_appc/*/cmd/abort", f"ssnn_appc/{VEHICLE}/*/hover")


def test_a_wildcard_get_on_every_key_of_a_flying_service_changes_nothing(tmp_path):
    """2e0221c: a plain GET on ssnn_appc/** (or .../cmd/**) ran hover and abort: the flight was aborted. Now every
    wildcard read, with or without a payload, runs nothing and is not answered by a command (the config queryable
    still answers it, as a read); a read on a command's exact key without a payload is refused with the reason; the
    flight goes to its end as if nothing was asked."""
    duration_s = 10.0
    with Flight(tmp_path, duration_s) as f:
        reads = {}
        for sel in WILDCARDS:
            reads[sel] = f.get(sel)
            reads[sel + " {}"] = f.get(sel, b"{}")
        exact = {kind: f.get(f"{CMD}/{kind}") for kind in KINDS}
        flying = f.svc.proc.poll() is None
        code, s, err = f.finish()
    assert flying, "the service stopped while it was read"
    assert s["sim_s"] == pytest.approx(duration_s, abs=0.01), (s["stop_reason"], err[-2000:])
    assert code == 0 and s["ran_to_end"] and "cmd/abort at" not in err and ": accepted" not in err, err[-3000:]
    for sel, replies in reads.items():
        assert all("/cmd/" not in key for key, _ in replies), f"a command answered the read {sel}: {replies}"
    assert any(key.endswith(f"{VEHICLE}/config") for key, _ in reads["ssnn_appc/**"]), "reads are still reads"
    for kind, replies in exact.items():
        assert len(replies) == 1 and replies[0][1]["accepted"] is False, (kind, replies)
        assert "payload" in replies[0][1]["reason"]
    c = s["commands"]
    assert c["accepted"] == 0 and c["received"] == len(KINDS), c
    assert c["reads_ignored"] >= 2 * len(WILDCARDS), c


def _nested_json(depth: int) -> bytes:
    return ('{"position_m": ' + "[" * depth + "]" * depth + "}").encode()


def _mission(toml: str) -> bytes:
    return json.dumps({"toml": toml}).encode()


HOSTILE = [  # (command, payload, a word the reason must hold)
    ("goto", b'{"position_m": [1e308, 1e308, 1e308]}', "within"),
    ("goto", b'{"position_m": [1e300, 0, 2.5]}', "within"),
    ("goto", b'{"position_m": [1e999, 0, 2.5]}', "finite"),
    ("goto", b'{"position_m": [NaN, 0, 2.5]}', "finite"),
    ("goto", _nested_json(30000), "nested"),
    ("hover", b"[" * 30000 + b"]" * 30000, "nested"),
    ("goto", b'{"position_m": [' + b"9" * 5000 + b', 0, 2.5]}', "JSON"),
    ("mission", _mission('[[segment]]\nkind = "hover"\nduration_s = inf\n'), "finite"),
    ("mission", _mission('[[segment]]\nkind = "goto"\nposition_m = [1e308, 1e308, 1e308]\n'), "within"),
    ("mission", _mission("a = " + "[" * 30000 + "]" * 30000 + "\n"), "nested"),
    ("mission", _mission('[[segment]]\nkind = "paper"\nduration_s = 1e308\n'), "magnitude"),
    ("mission", _mission('[[segment]]\nkind = "paper"\nduration_s = 90000\n'), "longer than a live command"),
    ("mission", _mission('[mission]\nmax_speed_m_s = 1e-300\n[[segment]]\nkind = "hover"\nduration_s = 1\n'),
     "max_speed_m_s"),
]


def test_hostile_numbers_and_payloads_are_refused_and_the_flight_goes_on(tmp_path):
    """2e0221c: goto [1e308, 1e308, 1e308] ended the flight ("internal error: OverflowError", hold, exit 2); JSON
    nested 30,000 deep raised RecursionError in the callback and got no reply; cmd/mission took an endless hover.
    Now each of these gets one reply, a refusal that says why, and the flight flies on to its end; a good command
    afterwards is still taken."""
    duration_s = 10.0
    with Flight(tmp_path, duration_s) as f:
        answers = [(kind, payload[:50], word, f.command(kind, payload)) for kind, payload, word in HOSTILE]
        good = f.command("goto", b'{"position_m": [1.0, 0.0, 2.5]}')
        code, s, err = f.finish()
    assert s["sim_s"] == pytest.approx(duration_s, abs=0.01), (s["stop_reason"], err[-2000:])
    assert code == 0 and s["ran_to_end"] and "internal error" not in err, err[-3000:]
    for kind, head, word, body in answers:
        assert body["accepted"] is False and word in body["reason"], (kind, head, body)
    assert good == {"command": "goto", "accepted": True}
    assert s["commands"]["accepted"] == 1 and s["commands"]["refused"] == len(HOSTILE)


# ------------------------------------------------------------------------------- in process: the plane's own guards
class _Payload:
    def __init__(self, data: bytes):
        self.data = data

    def to_bytes(self) -> bytes:
        return self.data


class _Query:
    def __init__(self, key: str, payload: bytes | None):
        self.key_expr, self.payload = key, None if payload is None else _Payload(payload)
        self.replies, self.dropped = [], False

    def reply(self, key, data) -> None:
        self.replies.append((key, json.loads(data)))

    def drop(self) -> None:
        self.dropped = True


class _Session:
    def __init__(self):
        self.callbacks = {}

    def declare_queryable(self, key, callback):
        self.callbacks[key] = callback
        return type("Q", (), {"undeclare": lambda self: None})()


def test_an_internal_error_refuses_one_command_and_the_plane_goes_on(monkeypatch):
    """The guard behind every check above: an exception in checking a command (on Zenoh's thread) or in applying it
    (in the flight loop) is that command's refusal, with its reason; the next command is taken as usual."""
    from offboard.service import commands

    session = _Session()
    plane = commands.CommandPlane(session, "ssnn_appc/x")
    on_goto = session.callbacks["ssnn_appc/x/cmd/goto"]
    wildcard = _Query("ssnn_appc/**", b"{}")
    on_goto(wildcard)
    assert wildcard.replies == [] and wildcard.dropped and plane.reads_ignored == 1 and plane.queue.empty()
    real_parse = commands.parse_command
    monkeypatch.setattr(commands, "parse_command", lambda kind, payload: 1 / 0)
    broken = _Query("ssnn_appc/x/cmd/goto", b'{"position_m": [1, 0, 2]}')
    on_goto(broken)
    assert broken.replies[0][1]["accepted"] is False and "ZeroDivisionError" in broken.replies[0][1]["reason"]
    monkeypatch.setattr(commands, "parse_command", real_parse)
    q1, q2 = (_Query("ssnn_appc/x/cmd/goto", b'{"position_m": [1, 0, 2]}') for _ in range(2))
    on_goto(q1)
    on_goto(q2)
    calls = []

    def apply(cmd):
        calls.append(cmd)
        if len(calls) == 1:
            raise OverflowError("cannot convert float infinity to integer")
        return None
    done = plane.poll(apply)
    assert len(done) == 1 and len(calls) == 2
    assert q1.replies[0][1]["accepted"] is False and "OverflowError" in q1.replies[0][1]["reason"]
    assert q2.replies[0][1] == {"command": "goto", "accepted": True}
    assert plane.report()["refused"] == 2 and plane.report()["accepted"] == 1


def test_an_accepted_command_is_logged_with_what_it_changes():
    """The run's messages (and the console) say where an accepted goto sends the vehicle, not only "accepted"; the
    reply stays the bare verdict."""
    from offboard.service import commands

    session, said = _Session(), []
    plane = commands.CommandPlane(session, "ssnn_appc/x", say=said.append)
    goto = _Query("ssnn_appc/x/cmd/goto", b'{"position_m": [3, -2, 4.5]}')
    session.callbacks["ssnn_appc/x/cmd/goto"](goto)
    mission = _Query("ssnn_appc/x/cmd/mission", b'{"name": "square"}')
    session.callbacks["ssnn_appc/x/cmd/mission"](mission)
    assert len(plane.poll(lambda cmd: None)) == 2
    assert said == ["zenoh cmd/goto: accepted, goto to (3, -2, 4.5) m from the mission origin",
                    "zenoh cmd/mission: accepted, mission built-in square"]
    assert plane.report()["log"] == [s.removeprefix("zenoh ") for s in said]
    assert goto.replies[0][1] == {"command": "goto", "accepted": True}


@pytest.mark.parametrize("position", [[1.0, "x", 2.0], [1.0, 2.0], [True, 0.0, 0.0], "home", None, {"x": 1}, 7])
def test_a_goto_without_three_numbers_is_refused_in_the_command_planes_words(position):
    """The goto's position goes through the config loader's one coercer; the reply keeps the plane's own words."""
    from offboard.service import commands

    with pytest.raises(ValueError, match=r"^goto needs position_m: three finite numbers \[x, y, z\] \(m\)$"):
        commands.parse_command("goto", json.dumps({"position_m": position}).encode())
    assert commands.parse_command("goto", b'{"position_m": [3, -2, 4.5]}').args == {"position_m": (3.0, -2.0, 4.5)}
