"""Zenoh telemetry (docs/design.md §7): telemetry, envelope, SSNN state and setpoints for dashboards.

Keys under ``<prefix>/<vehicle>`` (default prefix ``ssnn_appc``, vehicle ``vehicle<sysid>``); what each carries is
:mod:`.schema` (and docs/telemetry.md, made from it). Besides the topics, ``config`` is a queryable with the
effective configuration and ``alive`` a liveliness token present while the service runs.

Publishing runs on its own thread at its own rate: the control loop only hands over the latest
:class:`~.schema.TelemetrySnapshot` (built at the telemetry rate) and never waits for Zenoh or for JSON encoding.
The default session config (``configs/zenoh.json5``) is loopback only with multicast and gossip scouting off.
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path
from typing import Callable

from ..paths import DEFAULT_ZENOH_CONFIG
from .schema import TOPICS, TelemetrySnapshot

__all__ = ["Telemetry", "TelemetryError", "open_session", "open_session_waiting", "DEFAULT_ZENOH_CONFIG"]

WAIT_SAY_EVERY_S = 10.0  # a viewer waiting for Zenoh says so this often


class TelemetryError(RuntimeError):
    pass


def open_session(config_path: str | Path | None = None, overrides: dict[str, str] | None = None):
    """A Zenoh session from a JSON5 file (default: the loopback-only one); ``overrides`` are insert_json5 pairs."""
    import zenoh

    path = Path(config_path) if config_path else DEFAULT_ZENOH_CONFIG
    try:
        cfg = zenoh.Config.from_json5(path.read_text())
        for key, value in (overrides or {}).items():
            cfg.insert_json5(key, value)
        return zenoh.open(cfg)
    except OSError as exc:
        raise TelemetryError(f"cannot read {path}: {exc}") from exc
    except Exception as exc:  # zenoh raises its own ZError for bad config / busy endpoint / unreachable router
        raise TelemetryError(f"cannot open a session with {path}: {exc}") from exc


def open_session_waiting(config_path: str | Path | None, overrides: dict[str, str] | None, wait_s: float,
                         say: Callable[[str], None], where: str, retry_s: float = 1.0):
    """:func:`open_session`, tried again every ``retry_s`` while nothing answers at the endpoint, for up to
    ``wait_s`` seconds (0: one try): a viewer started before the service waits for it, as the service opens its
    Zenoh session only once it has found its vehicle and compiled its kernels. ``say`` gets a progress line at
    the first miss and every :data:`WAIT_SAY_EVERY_S`; any other error (an unreadable or bad config) is raised
    at once. The TelemetryError at the end says how long it waited."""
    t0 = time.monotonic()
    next_say = 0.0
    while True:
        try:
            return open_session(config_path, overrides)
        except TelemetryError as exc:
            waited = time.monotonic() - t0
            if "Unable to connect" not in str(exc):
                raise
            if waited >= wait_s:
                if wait_s > 0:
                    raise TelemetryError(f"{exc} (nothing answered in {waited:.0f} s of waiting)") from exc
                raise
            if waited >= next_say:
                say(f"waiting for Zenoh at {where}: nothing answers yet (a service opens it once it has found its "
                    f"vehicle); {waited:.0f} of at most {wait_s:g} s, Ctrl-C to give up")
                next_say = waited + WAIT_SAY_EVERY_S
            time.sleep(max(0.0, min(retry_s, wait_s - waited)))


class Telemetry:
    """The service's Zenoh publishers, queryable and liveliness token, and the thread that publishes."""

    def __init__(self, prefix: str, vehicle: str, zenoh_config: str | Path | None, effective_config: dict,
                 rate_hz: float = 50.0):
        import zenoh

        self.zenoh = zenoh
        self.prefix = f"{prefix}/{vehicle}"
        self.config_path = zenoh_config or DEFAULT_ZENOH_CONFIG
        self.rate_hz = rate_hz
        self.session = open_session(zenoh_config)
        enc = zenoh.Encoding.APPLICATION_JSON
        s = self.session
        try:
            self.pubs = {k: s.declare_publisher(f"{self.prefix}/{k}", encoding=enc)
                         for k in TOPICS}
            config_bytes = json.dumps(effective_config).encode()
            key = f"{self.prefix}/config"
            self.queryable = s.declare_queryable(key, lambda q: q.reply(key, config_bytes, encoding=enc))
            self.token = s.liveliness().declare_token(f"{self.prefix}/alive")
        except Exception as exc:  # e.g. a vehicle name that is not a valid key chunk
            s.close()
            raise TelemetryError(f"cannot declare {self.prefix}/...: {exc}") from exc
        self._latest: TelemetrySnapshot | None = None
        self._cond = threading.Condition()
        self._closed = False
        self.published = 0
        self._thread = threading.Thread(target=self._run, name="zenoh-telemetry", daemon=True)

    def describe(self) -> str:
        return f"config {self.config_path}, {self.rate_hz:g} Hz"

    def start(self) -> None:
        self._thread.start()

    def offer(self, snapshot: TelemetrySnapshot) -> None:
        """Hand over the latest snapshot (the previous one, if not yet sent, is replaced). Never blocks long."""
        with self._cond:
            self._latest = snapshot
            self._cond.notify()

    def _run(self) -> None:
        while True:
            with self._cond:
                while self._latest is None and not self._closed:
                    self._cond.wait(0.5)
                if self._closed and self._latest is None:
                    return
                snap, self._latest = self._latest, None
            self.publish(snap)

    def publish(self, snap: TelemetrySnapshot) -> None:
        try:
            for key, payload in snap.to_topics().items():
                self.pubs[key].put(payload)
            self.published += 1
        except Exception:  # a closing session: telemetry is best effort, the flight goes on
            pass

    def close(self, final: TelemetrySnapshot | None = None) -> None:
        """Publish ``final`` (if given) synchronously, stop the thread, undeclare everything, close the session."""
        with self._cond:
            self._closed = True
            self._cond.notify()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        if final is not None:
            self.publish(final)
        try:
            self.token.undeclare()
            self.queryable.undeclare()
            for pub in self.pubs.values():
                pub.undeclare()
        except Exception:
            pass
        self.session.close()
