"""``python -m offboard foxglove``: every vehicle on Zenoh, served to Foxglove over its WebSocket protocol.

It subscribes to ``<prefix>/**`` (like ``watch``: by default a Zenoh client of ``tcp/127.0.0.1:7447``, the service's
default endpoint) and serves the channels of :mod:`.channels` for each vehicle that publishes, through the official
``foxglove-sdk``'s WebSocket server, on ``127.0.0.1:8765`` by default (subprotocol ``foxglove.websocket.v1``).
A vehicle's channels are advertised when its first sample arrives. Message times are the vehicle's flight clock
from the wall-clock moment of its first sample (a new flight, whose clock starts again, gets a new anchor), so a
3D panel, plots and the timeline agree.
"""

from __future__ import annotations

import json
import signal
import sys
import threading
import time

from ..service.schema import TOPICS
from .channels import VehicleChannels

__all__ = ["Bridge", "foxglove_command"]


class Bridge:
    """Zenoh samples in, Foxglove channels out (one :class:`VehicleChannels` per vehicle, in one context)."""

    def __init__(self, prefix: str, context, on_vehicle=None):
        self.prefix = prefix
        self.context = context
        self.vehicles: dict[str, VehicleChannels] = {}
        self.anchor_ns: dict[str, int] = {}
        self.last_t: dict[str, float] = {}
        self.samples = 0
        self.refused = 0  # samples that were not JSON or did not fit the schema
        self.lock = threading.Lock()
        self.on_vehicle = on_vehicle

    def _clock(self, vehicle: str, d: dict) -> int:
        t = d.get("time_s") if isinstance(d.get("time_s"), (int, float)) else self.last_t.get(vehicle, 0.0)
        last = self.last_t.get(vehicle)
        if vehicle not in self.anchor_ns or (last is not None and t < last - 1.0):  # a new flight
            self.anchor_ns[vehicle] = time.time_ns() - int(t * 1e9)
        self.last_t[vehicle] = t
        return self.anchor_ns[vehicle] + int(round(t * 1e9))

    def on_sample(self, sample) -> None:
        """Zenoh callback: one sample of ``<prefix>/<vehicle>/<topic>``."""
        parts = str(sample.key_expr).split("/")
        if len(parts) < 3 or parts[0] != self.prefix:
            return
        vehicle, topic = parts[1], "/".join(parts[2:])
        if topic not in TOPICS:
            return  # config, alive, cmd/...
        try:
            d = json.loads(sample.payload.to_bytes())
        except ValueError:
            self.refused += 1
            return
        self.publish(vehicle, topic, d)

    def publish(self, vehicle: str, topic: str, d) -> None:
        with self.lock:
            ch = self.vehicles.get(vehicle)
            if ch is None:
                ch = self.vehicles[vehicle] = VehicleChannels(vehicle, context=self.context)
                if self.on_vehicle is not None:
                    self.on_vehicle(vehicle)
            try:
                ch.publish(topic, d, self._clock(vehicle, d))
                self.samples += 1
            except (KeyError, TypeError, ValueError, AttributeError):
                self.refused += 1

    def close(self) -> None:
        with self.lock:
            for ch in self.vehicles.values():
                ch.close()


def _session(args):
    """The Zenoh client session, waited for (bounded, ``--wait``) when started before the service."""
    from ..service.telemetry import open_session_waiting

    overrides = {}
    if args.zenoh_config is None:
        overrides = {"mode": '"client"', "connect/endpoints": json.dumps([args.connect]), "listen/endpoints": "[]"}

    def say(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    return open_session_waiting(args.zenoh_config, overrides, args.wait, say, args.zenoh_config or args.connect)


def _stop_on_signals() -> None:
    """Ctrl-C and SIGTERM end the bridge cleanly, even when a shell started it with SIGINT ignored."""
    def handler(signum, frame):
        raise KeyboardInterrupt

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, handler)


def foxglove_command(args) -> int:
    """The CLI command (``args``: --port, --host, --connect, --zenoh-config, --prefix, --duration, --quiet)."""
    import foxglove

    from ..service.telemetry import TelemetryError

    if not 0 <= args.port <= 65535:
        print(f"error: --port {args.port} is not a TCP port (0-65535; 0: any free one)", file=sys.stderr)
        return 2
    try:
        session = _session(args)
    except KeyboardInterrupt:
        return 130
    except TelemetryError as exc:
        print(f"error: cannot reach Zenoh at {args.zenoh_config or args.connect}: {exc}", file=sys.stderr)
        return 2
    ctx = foxglove.Context()
    try:
        server = foxglove.start_server(name="ssnn-appc offboard", host=args.host, port=args.port, context=ctx)
    except Exception as exc:  # the port is taken, the host is not ours
        session.close()
        print(f"error: cannot serve on {args.host}:{args.port}: {exc}", file=sys.stderr)
        return 2

    def said(vehicle: str) -> None:
        if not args.quiet:
            print(f"vehicle {vehicle}: channels /{vehicle}/... advertised", flush=True)

    bridge = Bridge(args.prefix, ctx, said)
    sub = session.declare_subscriber(f"{args.prefix}/**", bridge.on_sample)
    print(f"foxglove bridge: ws://{args.host}:{server.port} (Foxglove: Open connection > Foxglove WebSocket); "
          f"Zenoh {args.prefix}/** via {args.zenoh_config or args.connect}", flush=True)
    deadline = time.monotonic() + args.duration if args.duration else None
    _stop_on_signals()
    try:
        while deadline is None or time.monotonic() < deadline:
            time.sleep(0.2 if deadline is None else max(0.0, min(0.2, deadline - time.monotonic())))
    except KeyboardInterrupt:
        pass
    finally:
        sub.undeclare()
        session.close()
        bridge.close()
        server.stop()
    print(f"foxglove bridge: {bridge.samples} samples from {len(bridge.vehicles)} vehicle(s), {bridge.refused} "
          f"refused", flush=True)
    return 0
