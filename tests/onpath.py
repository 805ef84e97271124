"""An attacker *on the path* for the hostile tests (issue 23): a UDP relay between the service and simbridge that
forwards both ways and can inject datagrams that the service receives from the vehicle's own address.

What it models: on an unsigned link nothing tells a datagram of the vehicle from one that merely comes from the
vehicle's address (a program on the path, a shared radio, a raw socket). The relay's socket *is* that address: the
service pins it as the vehicle, simbridge sends to it (``--target``) and hears the service's setpoints from it.

Loopback only, one thread, bounded in time; the test stops it. ``inject(data)`` sends to the service;
``on_vehicle(data)`` (given) is called with every datagram from the vehicle after it is forwarded, and may return
datagrams to send to the service too (``before=True``: ahead of the real one).
"""

from __future__ import annotations

import socket
import threading
import time

__all__ = ["Relay"]


class Relay(threading.Thread):
    def __init__(self, service_port: int, limit_s: float = 300.0, on_vehicle=None, before: bool = False):
        super().__init__(daemon=True)
        self.service = ("127.0.0.1", int(service_port))
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.address = self.sock.getsockname()
        self.vehicle: tuple | None = None  # simbridge's address, learnt from its first datagram
        self.on_vehicle, self.before = on_vehicle, before
        self.deadline = time.monotonic() + limit_s
        self.halt = threading.Event()
        self.lock = threading.Lock()
        self.forwarded = {"to_service": 0, "to_vehicle": 0}
        self.injected = 0

    def inject(self, data: bytes) -> None:
        """One datagram to the service, from the vehicle's address."""
        with self.lock:
            try:
                self.sock.sendto(data, self.service)
                self.injected += 1
            except OSError:
                pass

    def run(self) -> None:
        try:
            while not self.halt.is_set() and time.monotonic() < self.deadline:
                try:
                    data, addr = self.sock.recvfrom(65535)
                except OSError:
                    continue
                if addr == self.service:
                    if self.vehicle is not None:
                        self._send(data, self.vehicle, "to_vehicle")
                    continue
                if self.vehicle is None:
                    self.vehicle = addr
                if addr != self.vehicle:
                    continue
                extra = self.on_vehicle(data) if self.on_vehicle is not None else ()
                if self.before:
                    for d in extra or ():
                        self.inject(d)
                self._send(data, self.service, "to_service")
                if not self.before:
                    for d in extra or ():
                        self.inject(d)
        finally:
            self.sock.close()

    def _send(self, data: bytes, to, counter: str) -> None:
        with self.lock:
            try:
                self.sock.sendto(data, to)
                self.forwarded[counter] += 1
            except OSError:
                pass

    def stop(self) -> "Relay":
        self.halt.set()
        self.join(5)
        return self
