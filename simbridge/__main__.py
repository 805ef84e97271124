"""``python -m simbridge``: run the built-in MAVLink quadrotor. See ``--help``."""

from __future__ import annotations

import argparse
import ipaddress
import math
import sys
from pathlib import Path

from .ending import DEFAULT_AFTER_HANDOVER_S, DEFAULT_HOVER_RADIUS_M
from .options import DEFAULT_CONFIG, DEFAULT_PARAMS, DEFAULT_RATES_HZ, PERSONALITIES, BridgeOptions

EPILOG = """\
streams (--rate NAME=HZ, 0 = off): {streams}.
  px4 defaults: {px4rates}.
  ardupilot: only HEARTBEAT until SET_MESSAGE_INTERVAL or REQUEST_DATA_STREAM asks.
parameters (--param NAME=VALUE, also PARAM_SET over MAVLink):
  px4: {px4params}
  ardupilot: {apparams}

Frames: LOCAL_POSITION_NED is NED, ATTITUDE rates are FRD body rates, quaternions are NED <- FRD [w,x,y,z];
SET_ATTITUDE_TARGET thrust 0..1 is thrust / thrust_max_N of the config; SET_ACTUATOR_CONTROL_TARGET group 0:
controls[0:3] FRD torques -1..1 times torque_max_N_m, controls[3] thrust 0..1. See docs/frames.md.
On exit (SIGTERM, SIGINT, --duration, --timeout) a JSON line of counters goes to stderr (and to --stats FILE).
"""


def _address(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep:
        host, port = "127.0.0.1", text
    host = host or "127.0.0.1"
    try:
        port_i = int(port)
        ip = ipaddress.ip_address(host)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT with a numeric IPv4 host, got {text!r}") from exc
    if not 0 <= port_i <= 65535 or ip.version != 4:
        raise argparse.ArgumentTypeError(f"bad address {text!r}")
    if ip.is_multicast or str(ip) == "255.255.255.255" or str(ip).endswith(".255"):
        raise argparse.ArgumentTypeError(f"{text}: broadcast and multicast addresses are not allowed")
    return str(ip), port_i


def _key_value(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    try:
        return name.strip(), float(value)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{text!r}: value is not a number") from exc


def _push(text: str) -> tuple:
    """``FX,FY,FZ@T0+DURATION`` -> ((fx, fy, fz), t0, duration)."""
    force, at, when = text.partition("@")
    t0, plus, dur = when.partition("+")
    try:
        f = tuple(float(v) for v in force.split(","))
        t0_s, dur_s = float(t0), float(dur)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected FX,FY,FZ@T0+DURATION (N, s), got {text!r}") from exc
    if not (at and plus and len(f) == 3 and all(math.isfinite(v) and abs(v) <= 1e4 for v in f)
            and math.isfinite(t0_s) and t0_s >= 0.0 and math.isfinite(dur_s) and 0.0 < dur_s <= 3600.0):
        raise argparse.ArgumentTypeError(f"expected FX,FY,FZ@T0+DURATION with |F| <= 1e4 N, T0 >= 0, "
                                         f"0 < DURATION <= 3600 s, got {text!r}")
    return f, t0_s, dur_s


def _probability(text: str) -> float:
    p = float(text)
    if not 0.0 <= p <= 1.0:
        raise argparse.ArgumentTypeError(f"a probability in [0, 1], got {text}")
    return p


def _vehicle_arguments(p: argparse.ArgumentParser) -> None:
    """The "vehicle" group of :func:`build_parser`."""
    veh = p.add_argument_group("vehicle")
    veh.add_argument("--personality", choices=PERSONALITIES, default="px4",
                     help="autopilot to behave like on the wire (default px4)")
    veh.add_argument("--config", type=Path, default=DEFAULT_CONFIG,
                     help="TOML config (default configs/paper.toml): the vehicle is its [plant] (mass, inertia, "
                          "thrust_max_N, torque_max_N_m: the normalisation of setpoints; each key defaults to "
                          "[model]'s), the initial state is [scenario]'s, the disturbance [disturbance]'s, the sensor "
                          "noise on the telemetry [noise]'s")
    veh.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", dest="overrides",
                     help="override one config key (repeatable; VALUE is TOML, a bare word a string), e.g. "
                          "plant.mass_kg=2.5, disturbance.kind=gust, noise.position_m=0.01")
    veh.add_argument("--no-disturbance", action="store_true",
                     help="turn the configured disturbance (default eq. 65) off. When on, its clock starts when the "
                          "vehicle first enters OFFBOARD (px4) or GUIDED/GUIDED_NOGPS (ardupilot)")
    veh.add_argument("--push", type=_push, default=None, metavar="FX,FY,FZ@T0+DURATION",
                     help="push the vehicle: a constant force (N, paper frame: x, y horizontal, z up) from T0 for "
                          "DURATION seconds of the scenario clock (the disturbance's: it starts at the first "
                          "offboard / guided entry), added to [disturbance]; e.g. 5,0,0@20+2")
    veh.add_argument("--initial-position", type=float, nargs=3, metavar=("X", "Y", "Z"), default=None,
                     help="start here instead of the scenario's p(0) (paper frame: x, y horizontal, z up, m)")
    veh.add_argument("--initial-yaw", type=float, default=None, metavar="PSI",
                     help="start with this paper-frame yaw psi (rad) instead of the scenario's")
    veh.add_argument("--param", type=_key_value, action="append", default=[], metavar="NAME=VALUE",
                     help="set an autopilot parameter at start (repeatable; list below)")


def build_parser() -> argparse.ArgumentParser:
    fmt = lambda d: ", ".join(f"{k}={v:g}" for k, v in d.items())  # noqa: E731
    epilog = EPILOG.format(streams=", ".join(DEFAULT_RATES_HZ["px4"]), px4rates=fmt(DEFAULT_RATES_HZ["px4"]),
                           px4params=fmt({k: v for k, (v, _) in DEFAULT_PARAMS["px4"].items()}),
                           apparams=fmt({k: v for k, (v, _) in DEFAULT_PARAMS["ardupilot"].items()}))
    p = argparse.ArgumentParser(
        prog="python -m simbridge",
        description="A MAVLink quadrotor (the paper's plant, eq. 1-4, and disturbance, eq. 65) that behaves on the "
                    "wire like PX4 SITL (default) or ArduCopter. Loopback only unless told otherwise.",
        epilog=epilog, formatter_class=argparse.RawDescriptionHelpFormatter)
    net = p.add_argument_group("network")
    net.add_argument("--udp", type=int, default=14550, metavar="PORT",
                     help="send to 127.0.0.1:PORT, and to the peers (--peer; default 14550, the GCS port PX4 "
                          "sends to)")
    net.add_argument("--bind", type=_address, default=("127.0.0.1", 0), metavar="HOST:PORT",
                     help="local address of the one socket (default 127.0.0.1:0, a free port; it is logged)")
    net.add_argument("--target", type=_address, default=None, metavar="HOST:PORT",
                     help="where to send, besides the live peers (default 127.0.0.1:--udp)")
    net.add_argument("--peer", type=_address, action="append", default=[], metavar="HOST:PORT",
                     help="also send the streams to HOST:PORT, always (repeatable: a GCS beside the service). On "
                          "an unsigned link these and the target are the only peers: a stranger that talks to us "
                          "gets nothing; with signing, a sender of two signed messages in sequence is a peer too")
    net.add_argument("--sysid", type=int, default=1, help="MAVLink system id (default 1)")
    net.add_argument("--compid", type=int, default=1, help="MAVLink component id (default 1, the autopilot)")
    net.add_argument("--signing-key", type=Path, default=None, metavar="FILE",
                     help="MAVLink 2 signing: sign everything sent; ignore (and count) unsigned or badly signed "
                          "commands and setpoints. FILE holds exactly 32 raw bytes or 64 hex digits (anything else "
                          "is an error; a warning if others can read it)")
    net.add_argument("--signing-passphrase", type=Path, default=None, metavar="FILE",
                     help="signing with a passphrase instead of --signing-key: FILE holds one line of at least 8 "
                          "characters; key = sha256(passphrase), as MAVProxy")
    net.add_argument("--signing-state", type=Path, default=None, metavar="FILE",
                     help="where the signing stream timestamps persist across restarts, so a signed packet "
                          "replayed to a restarted simbridge is refused (default: next to the key, "
                          "KEYFILE.simbridge-sysidN.signing-state; it must be writable)")
    _vehicle_arguments(p)
    tim = p.add_argument_group("timing and streams")
    tim.add_argument("--lockstep", action="store_true",
                     help="advance the sim one control period per received setpoint and answer with ATTITUDE + "
                          "LOCAL_POSITION_NED at once; time_boot_ms is sim time. Otherwise real time at 1 kHz")
    tim.add_argument("--lockstep-period-ms", type=float, default=1.0, metavar="MS",
                     help="sim time per setpoint in lockstep (default 1 ms = one plant step)")
    tim.add_argument("--lockstep-fast-step", action="store_true",
                     help="with [noise] state_rate_hz: each setpoint buys --lockstep-period-ms (the controller's own "
                          "fast step) and the estimate comes on its schedule inside it; every answer carries "
                          "SYSTEM_TIME, and ATTITUDE + LOCAL_POSITION_NED only when an estimate fell due (default: "
                          "each setpoint buys the gap to the next estimate)")
    tim.add_argument("--lockstep-spin-us", type=float, default=0.0, metavar="US",
                     help="in lockstep, wait for each setpoint by asking the socket without sleeping for up to US "
                          "microseconds, then sleep (default 0: sleep at once). For a client on a CPU of its own "
                          "(the service's [service] lockstep_cpu = \"split\" passes it, and pins this process to "
                          "another CPU): no wake-up per exchange, at the cost of a busy CPU; on a CPU the client "
                          f"needs it only slows both. At most {MAX_LOCKSTEP_SPIN_US:g}")
    tim.add_argument("--rate", type=_key_value, action="append", default=[], metavar="NAME=HZ",
                     help="stream rate override in Hz (repeatable; names below)")
    tim.add_argument("--duration", type=float, default=None, metavar="S",
                     help="exit after S seconds of simulated time")
    tim.add_argument("--timeout", type=float, default=None, metavar="S",
                     help="exit after S seconds of wall time (a safety net for scripts and tests)")
    flt = p.add_argument_group("fault injection (seeded, both directions, whole datagrams)")
    flt.add_argument("--loss", type=_probability, default=0.0, metavar="P", help="drop a datagram with probability P")
    flt.add_argument("--delay-ms", type=float, default=0.0, metavar="D", help="delay every datagram by D ms")
    flt.add_argument("--duplicate", type=_probability, default=0.0, metavar="P",
                     help="send/deliver a datagram twice with probability P")
    flt.add_argument("--seed", type=int, default=0, help="seed of the fault injector (default 0)")
    _add_output(p.add_argument_group("output"))
    return p


def _add_output(out) -> None:
    out.add_argument("--stats", type=Path, default=None, metavar="FILE", help="write the counters as JSON on exit")
    out.add_argument("--truth", type=Path, default=None, metavar="FILE",
                     help="write the true position and the estimate streamed for it (paper frame, m) every 10 ms "
                          "of the scenario clock as CSV on exit: judge a flight on where the vehicle really was")
    out.add_argument("--after-handover-s", type=float, default=DEFAULT_AFTER_HANDOVER_S, metavar="S",
                     help="after a hand-over (offboard left while armed and airborne) fly the autopilot's hold or LAND "
                          "for S seconds of sim time, or until landed and disarmed; in lockstep on simbridge's own "
                          "clock when the client stops (the first SIGTERM / SIGINT flies it out, a second stops at "
                          f"once; default {DEFAULT_AFTER_HANDOVER_S:g}; 0: off, the lockstep clock stands still)")
    out.add_argument("--hover-radius-m", type=float, default=DEFAULT_HOVER_RADIUS_M, metavar="M",
                     help="the hold caught the vehicle (\"hovering\") within M metres of the hand-over point "
                          f"(default {DEFAULT_HOVER_RADIUS_M:g})")
    out.add_argument("--ending", type=Path, default=None, metavar="FILE",
                     help="write where the flight ended after the hand-over (hovering, landed, on_ground, crashed "
                          "with the speed at ground contact, airborne, retaken) as JSON, when the window closes")
    out.add_argument("--verbose", action="store_true", help="log every received message except setpoints (to stderr)")
    out.add_argument("--ready-file", type=Path, default=None, metavar="FILE",
                     help="create FILE once the kernels are compiled (or loaded from the cache) and the socket is "
                          "open, just before the first HEARTBEAT: what a parent that started this waits for (the "
                          "service's --sim), so a first compile is never mistaken for a missing vehicle")


# OURS: bounds of the numeric flags (anything outside is a one-line error, never a traceback)
MAX_LOCKSTEP_PERIOD_MS = 1000.0
MAX_LOCKSTEP_SPIN_US = 100_000.0  # --lockstep-spin-us (the service's [service] lockstep_spin_us has the same range)
MAX_INITIAL_POSITION_M = 100_000.0


def _finite(name: str, value, lo: float = -math.inf, hi: float = math.inf, lo_open: bool = False) -> None:
    if value is None:
        return
    if not math.isfinite(value) or value < lo or value > hi or (lo_open and value == lo):
        if hi == math.inf:
            bound = f"> {lo:g}" if lo_open else f">= {lo:g}"
        else:
            bound = f"in ({lo:g}, {hi:g}]" if lo_open else f"in {lo:g}..{hi:g}"
        raise ValueError(f"{name} must be a finite number {bound}, got {value:g}")


def _check_stats_path(path: Path | None, flag: str = "--stats") -> None:
    """--stats (and --truth) is written on exit: find out now (by opening it) that it cannot be, not after the run."""
    if path is None:
        return
    existed = path.exists()
    try:
        with open(path, "a"):
            pass
    except OSError as exc:
        raise ValueError(f"{flag} {path}: cannot write: {exc.strerror or exc}") from exc
    if not existed:
        path.unlink()


def check_args(args: argparse.Namespace) -> None:
    """Raises ValueError (one line) for a flag value simbridge cannot run with."""
    if not 1 <= args.udp <= 65535:
        raise ValueError(f"--udp must be a port in 1..65535, got {args.udp}")
    for name, v in (("--sysid", args.sysid), ("--compid", args.compid)):
        if not 1 <= v <= 255:
            raise ValueError(f"{name} must be a MAVLink id in 1..255, got {v}")
    _finite("--lockstep-period-ms", args.lockstep_period_ms, 0.0, MAX_LOCKSTEP_PERIOD_MS, lo_open=True)
    _finite("--lockstep-spin-us", args.lockstep_spin_us, 0.0, MAX_LOCKSTEP_SPIN_US)
    _finite("--delay-ms", args.delay_ms, 0.0)
    _finite("--duration", args.duration, 0.0, lo_open=True)
    _finite("--timeout", args.timeout, 0.0, lo_open=True)
    for v in args.initial_position or ():
        _finite("--initial-position", v, -MAX_INITIAL_POSITION_M, MAX_INITIAL_POSITION_M)
    _finite("--initial-yaw", args.initial_yaw)
    _finite("--after-handover-s", args.after_handover_s, 0.0, 3600.0)
    _finite("--hover-radius-m", args.hover_radius_m, 0.0, 1000.0, lo_open=True)
    for name, hz in args.rate:
        _finite(f"--rate {name}", hz, 0.0)
    _check_stats_path(args.stats)
    _check_stats_path(args.truth, "--truth")
    _check_stats_path(args.ending, "--ending")


def _signing_key(args: argparse.Namespace) -> tuple[bytes | None, Path | None]:
    """(key, its file) from --signing-key or --signing-passphrase (ValueError for a bad or weak one); a warning
    if the file can be read by others."""
    from offboard.mavlink.signing import KeyFile, key_file_warning, load_signing_key

    if args.signing_key is not None and args.signing_passphrase is not None:
        raise ValueError("give --signing-key or --signing-passphrase, not both")
    path = args.signing_key or args.signing_passphrase
    if path is None:
        return None, None
    source = KeyFile(path, passphrase=args.signing_passphrase is not None)
    key = load_signing_key(source)
    warning = key_file_warning(source)
    if warning is not None:
        print(f"simbridge: warning: {warning}", file=sys.stderr)
    return key, path


def options_from_args(args: argparse.Namespace) -> BridgeOptions:
    from offboard.mavlink.signing import SigningState

    check_args(args)
    key, key_path = _signing_key(args)
    target = args.target if args.target is not None else ("127.0.0.1", args.udp)
    for host in (args.bind[0], target[0], *(h for h, _ in args.peer)):
        if not host.startswith("127."):
            print(f"simbridge: warning: {host} is not a loopback address", file=sys.stderr)
    return BridgeOptions(
        personality=args.personality, config=args.config, overrides=tuple(args.overrides), sysid=args.sysid,
        compid=args.compid, bind=args.bind,
        target=target, peers=tuple(args.peer), disturbance=False if args.no_disturbance else None,
        push=args.push,
        initial_position_m=tuple(args.initial_position) if args.initial_position else None,
        initial_yaw_rad=args.initial_yaw, lockstep=args.lockstep, lockstep_period_s=args.lockstep_period_ms / 1000.0,
        lockstep_fast_step=args.lockstep_fast_step, lockstep_spin_s=args.lockstep_spin_us * 1e-6,
        rates_hz=dict(args.rate), params=dict(args.param), loss=args.loss, delay_ms=args.delay_ms,
        duplicate=args.duplicate, seed=args.seed,
        signing_key=key,
        signing_state_path=(args.signing_state or SigningState.default_path(key_path, f"simbridge-sysid{args.sysid}"))
        if key is not None else None,
        duration_s=args.duration, timeout_s=args.timeout, stats_path=args.stats, truth_path=args.truth,
        after_handover_s=args.after_handover_s, hover_radius_m=args.hover_radius_m, ending_path=args.ending,
        verbose=args.verbose)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        options = options_from_args(args)
        from .bridge import SimBridge

        bridge = SimBridge(options)  # (compiles the kernels, or loads them from the cache, then opens the socket)
        if args.ready_file is not None:
            args.ready_file.write_text(f"{bridge.address[0]}:{bridge.address[1]}\n")
    except (ValueError, OSError, OverflowError) as exc:
        print(f"simbridge: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C while compiling: numba writes a cache entry whole or not at all
        print("simbridge: interrupted during start-up", file=sys.stderr)
        return 130
    bridge.run(install_signal_handlers=True)
    if bridge.stats_error is not None:
        print(f"simbridge: error: {bridge.stats_error}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
