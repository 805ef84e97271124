"""What a service run is asked to do: the command line as one value (``python -m offboard [flags]``)."""

from __future__ import annotations

import ipaddress
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from ..mavlink.signing import KeyFile
from ..paths import DEFAULT_CONFIG
from .setpoints import OUTPUTS

__all__ = ["ServiceOptions"]


@dataclass
class ServiceOptions:
    udp_port: int = 14550
    auto_port: bool = False  # --sim without --udp: if udp_port is taken, both ends move to a free port
    host: str = "127.0.0.1"
    config: Path = DEFAULT_CONFIG
    overrides: tuple[str, ...] = ()  # --set section.key=value, applied to the config (and to the built-in sim's)
    output: str = "attitude"  # one of OUTPUTS (setpoints.OutputMode)
    controller: str = "ssnn-appc"
    duration_s: float | None = None  # default: the scenario's
    out_dir: Path | None = None  # default runs/flight-<time>
    sysid: int | None = None  # fly this system (default: the first autopilot heard)
    vehicle: str | None = None  # Zenoh name (default vehicle<sysid>)
    vehicle_address: str | None = None  # HOST:PORT the vehicle sends from: pins discovery (offboard.service.discovery)
    signing_key: Path | None = None  # 32 raw bytes or 64 hex digits
    signing_passphrase: Path | None = None  # or a file with a passphrase (key = sha256 of it)
    zenoh_config: Path | None = None
    no_zenoh: bool = False
    sim: bool = False  # start the built-in simbridge first
    lockstep: bool = False
    sim_personality: str = "px4"
    sim_args: list[str] = field(default_factory=list)
    control_rate_hz: float | None = None  # default 1 / scenario dt (1 kHz)
    quiet: bool = False
    land_on_exit: bool = False
    mission: str | None = None  # a built-in mission's name or a mission file; default [scenario] mission
    accept_commands: bool = False  # Zenoh cmd/goto, hover, mission, land, abort (offboard.service.commands)
    no_tlog: bool = False  # write no flight.tlog
    # writes the run folder's flight.mcap (runlog.RunRecording): the command line hands in Foxglove's writer, which
    # the service may not import; None writes none
    recording: Callable[..., dict] | None = field(default=None, repr=False, compare=False)

    @property
    def pinned_address(self) -> tuple[str, int] | None:
        """--vehicle-address as (host, port); None if not given or not an IPv4 HOST:PORT."""
        host, sep, port = (self.vehicle_address or "").rpartition(":")
        try:
            ip, port_i = ipaddress.IPv4Address(host), int(port)
        except ValueError:
            return None
        return (str(ip), port_i) if sep and 1 <= port_i <= 65535 else None

    @property
    def key_file(self) -> KeyFile | None:
        """The signing key's file (and whether it holds a passphrase); None without signing."""
        if self.signing_passphrase is not None:
            return KeyFile(Path(self.signing_passphrase), passphrase=True)
        return KeyFile(Path(self.signing_key)) if self.signing_key is not None else None

    def problem(self) -> str | None:
        """What is wrong with these options, as the error line says it; None if nothing."""
        if not 1 <= self.udp_port <= 65535:
            return f"--udp must be a port in 1..65535, got {self.udp_port}"
        if self.sysid is not None and not 1 <= self.sysid <= 255:
            return f"--sysid must be a MAVLink system id in 1..255, got {self.sysid}"
        if self.vehicle_address is not None and self.pinned_address is None:
            return f"--vehicle-address must be HOST:PORT with a numeric IPv4 host, got {self.vehicle_address!r}"
        if self.signing_key is not None and self.signing_passphrase is not None:
            return "give --signing-key or --signing-passphrase, not both"
        return self._flight_problem()

    def _flight_problem(self) -> str | None:
        if self.output not in OUTPUTS:
            return f"--output must be one of {', '.join(OUTPUTS)}"
        if self.control_rate_hz is not None and not (0 < self.control_rate_hz <= 10000):
            return "--control-rate must be in (0, 10000] Hz"
        if self.duration_s is not None and not (self.duration_s > 0 and math.isfinite(self.duration_s)):
            return "--duration must be > 0"
        return None
