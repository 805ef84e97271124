"""``python -m offboard watch``: a terminal dashboard of every vehicle publishing under ``<prefix>/**`` on Zenoh.

It connects as a client to the service's endpoint (default tcp/127.0.0.1:7447), or, with ``--router``, is itself
the router several services connect to (each with ``--zenoh-config configs/zenoh-client.json5``). On a terminal
it redraws a table twice a second; otherwise (or with ``--once``) it prints plain lines. Payloads are read with the
service's telemetry schema (:mod:`offboard.service.schema`); one that does not fit it is counted, not shown.
"""

from __future__ import annotations

import json
import sys
import threading
import time

from .service.schema import EnvelopeTopic, NetworkTopic, SetpointTopic, VehicleTopic, decode_topic

__all__ = ["Dashboard", "watch_command"]


class Dashboard:
    """Latest payload per (vehicle, topic), decoded by the schema, plus liveliness, filled by Zenoh callbacks."""

    def __init__(self, prefix: str):
        self.prefix = prefix
        self.data: dict[str, dict[str, object]] = {}
        self.alive: dict[str, bool] = {}
        self.counts: dict[str, int] = {}
        self.unreadable = 0  # payloads that are not JSON or do not fit the schema
        self.lock = threading.Lock()

    def on_sample(self, sample) -> None:
        key = str(sample.key_expr)
        head = self.prefix + "/"
        if not key.startswith(head):
            return
        parts = key[len(head):].split("/")
        if len(parts) < 2:
            return
        vehicle, topic = parts[0], "/".join(parts[1:])
        try:
            topic_data = decode_topic(topic, json.loads(sample.payload.to_bytes()))
        except (ValueError, UnicodeDecodeError):
            topic_data = None
        with self.lock:
            if topic_data is None:
                self.unreadable += 1
                return
            self.data.setdefault(vehicle, {})[topic] = topic_data
            self.counts[vehicle] = self.counts.get(vehicle, 0) + 1

    def on_liveliness(self, sample) -> None:
        import zenoh

        key = str(sample.key_expr)
        head = self.prefix + "/"
        if key.startswith(head) and "/" in key[len(head):]:
            with self.lock:
                self.alive[key[len(head):].split("/")[0]] = sample.kind == zenoh.SampleKind.PUT

    def lines(self) -> list[str]:
        out = [f"{'vehicle':12s} {'alive':5s} {'mode':9s} {'t (s)':>7s} {'|e_p| (m)':>9s} {'|e_a| (rad)':>11s} "
               f"{'rho_x':>6s} {'viol':>5s} {'N_pos':>5s} {'N_att':>5s} {'thrust':>6s} {'sat':>4s} {'msgs':>6s}"]
        with self.lock:
            for v in sorted(set(self.data) | set(self.alive)):
                out.append(self._line(v))
        return out

    def _line(self, v: str) -> str:
        d = self.data.get(v, {})
        tel: VehicleTopic | None = d.get("telemetry")
        env: EnvelopeTopic | None = d.get("envelope")
        sp: SetpointTopic | None = d.get("setpoint")
        np_: NetworkTopic | None = d.get("ssnn/position")
        na: NetworkTopic | None = d.get("ssnn/attitude")
        viol = sum(a.violations for a in env.axes.values()) if env and env.axes else "-"
        rho_x = env.axes["x"].rho if env and "x" in env.axes else None
        sat = ("yes" if any(sp.saturated.values()) else "no") if sp and sp.saturated else "-"
        return (f"{v:12s} {('yes' if self.alive.get(v) else 'no'):5s} {(tel.mode if tel else '-'):9s} "
                f"{_f(tel and tel.time_s, 7, 2)} {_f(tel and _norm(tel.position_error_m), 9, 4)} "
                f"{_f(tel and _norm(tel.attitude_error_rad), 11, 5)} {_f(rho_x, 6, 3)} {str(viol):>5s} "
                f"{str(np_.neurons if np_ else '-'):>5s} {str(na.neurons if na else '-'):>5s} "
                f"{_f(sp and sp.thrust, 6, 3)} {sat:>4s} {self.counts.get(v, 0):6d}")


def _norm(v):
    if not v:
        return None
    return sum(x * x for x in v) ** 0.5


def _f(v, w, p):
    return f"{v:{w}.{p}f}" if isinstance(v, (int, float)) and not isinstance(v, bool) else f"{'-':>{w}s}"


def _say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def watch_command(args) -> int:
    from .service.telemetry import TelemetryError, open_session_waiting

    overrides = {}
    if args.zenoh_config is None:
        if args.router:
            overrides = {"mode": '"router"', "listen/endpoints": json.dumps([args.connect]),
                         "connect/endpoints": "[]"}
        else:
            overrides = {"mode": '"client"', "connect/endpoints": json.dumps([args.connect]),
                         "listen/endpoints": "[]"}
    where = args.zenoh_config or args.connect
    try:
        # a router listens, it waits for nobody; a client waits (bounded) for the service it connects to
        session = open_session_waiting(args.zenoh_config, overrides, 0.0 if args.router else args.wait, _say, where)
    except KeyboardInterrupt:
        return 130
    except TelemetryError as exc:
        print(f"error: cannot reach Zenoh at {where}: {exc}\n(is a service running? start one with "
              "`python -m offboard --sim --lockstep`, or run `python -m offboard watch --router` first)",
              file=sys.stderr)
        return 2
    board = Dashboard(args.prefix)
    sub = session.declare_subscriber(f"{args.prefix}/**", board.on_sample)
    live = session.liveliness().declare_subscriber(f"{args.prefix}/*/alive", board.on_liveliness, history=True)
    tty = sys.stdout.isatty() and not args.once
    duration = args.duration if args.duration else (2.0 if args.once else None)  # --once alone: a 2 s look
    deadline = time.monotonic() + duration if duration else None
    try:
        while deadline is None or time.monotonic() < deadline:
            time.sleep(0.5 if deadline is None else max(0.0, min(0.5, deadline - time.monotonic())))
            if tty:
                sys.stdout.write("\x1b[H\x1b[2J" + f"ssnn-appc vehicles on Zenoh ({args.prefix}/**), Ctrl-C to quit\n"
                                 + "\n".join(board.lines()) + "\n")
                sys.stdout.flush()
            elif not args.once:
                lines = board.lines()
                print("\n".join(lines[1:]) if len(lines) > 1 else "(no vehicle yet)", flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        if args.once or not tty:
            print("\n".join(board.lines()), flush=True)
        sub.undeclare()
        live.undeclare()
        session.close()
    return 0
