"""Command line: ``python -m offboard [service flags]`` or ``python -m offboard <command>``.

Without a command it is the MAVLink offboard service (``python -m offboard --udp 14550``). Commands:
  simulate   fly the paper scenario offline (plant + controller in one process, no networking)
  report     draw the paper's figures 5-12 from a run folder (offline or flight)
  compare    simulate every controller on the same scenario and print/write the comparison table
  watch      a terminal dashboard of every vehicle publishing on Zenoh
  foxglove   a Foxglove WebSocket bridge of every vehicle on Zenoh (3D scene, envelopes, networks, setpoints)
  sweep      a study: a grid of offline runs (axes over --set keys x controllers x repeats), locally or on Dask
"""

from __future__ import annotations

import argparse
import json
import shlex
import signal
import sys
from pathlib import Path

_START_UP_SIGINT: list[int] = []  # a Ctrl-C that came before a command's own handling (module docstring of main)


def _start_up_sigint(signum, frame):
    """Ctrl-C in the start-up: noted, then raised as usual. A KeyboardInterrupt raised while importlib runs a weakref
    callback is only printed ("Exception ignored in: _get_module_lock...") and lost, and the run went on (seen once
    in a fresh clone's CI); the note is checked again once the imports are done (:meth:`_StopFlag.install`)."""
    _START_UP_SIGINT.append(signum)
    raise KeyboardInterrupt


if signal.getsignal(signal.SIGINT) is signal.default_int_handler:  # (not where the caller ignores it)
    signal.signal(signal.SIGINT, _start_up_sigint)

from .paths import DEFAULT_CONFIG, new_run_dir  # noqa: E402  (after the handler: the imports are the start-up)

DEFAULT_UDP_PORT = 14550  # the usual MAVLink GCS port, where PX4 SITL and simbridge send by default


EXAMPLES = """examples:
  python -m offboard --sim --lockstep --output torque     # fly the built-in vehicle (make demo)
  python -m offboard --udp 14540 --output attitude        # a PX4 SITL's offboard port
  python -m offboard simulate --config configs/paper.toml --out runs/paper
  python -m offboard simulate --set plant.mass_kg=2.5 --out runs/heavy     # the vehicle heavier than the model
  python -m offboard simulate --config configs/airframes/x500.toml --mission square   # PX4's x500, from the ground
  python -m offboard compare --set model.torque_max_N_m=[50,50,50] --set disturbance.scale=2
  python -m offboard simulate --controller ft-do --duration 20 --out runs/ftdo
  python -m offboard report runs/paper --compare runs/ftdo
  python -m offboard compare --out runs/compare --markdown
  python -m offboard sweep configs/sweeps/robustness.toml --workers 2   # a study; rerun to resume
"""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m offboard",
        description="SSNN-APPC offboard controller (Liu et al., IEEE Access 2023). Without a command: the MAVLink "
                    "offboard service, which waits for a vehicle's HEARTBEAT on UDP and flies it (--sim starts the "
                    "built-in one). Commands: offline simulation, reports, comparison, Zenoh dashboard, "
                    "Foxglove bridge, sweeps (studies over a grid of runs, locally or on Dask).",
        formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EXAMPLES)
    _add_service_args(p.add_argument_group("the offboard service (no command)"))
    sub = p.add_subparsers(dest="command", metavar="command")
    _add_simulate(sub)
    from .report import build_parser as report_parser

    report_parser(sub.add_parser("report", help="draw the paper's figures (5-12) from a run folder",
                                 description="Read DIR/controller.csv and DIR/summary.json and write PNG figures."))
    _add_compare(sub)
    _add_watch(sub)
    _add_sweep(sub)
    _add_foxglove(sub)
    return p


SET_HELP = ("override one config key, section.key=VALUE (repeatable; VALUE is TOML: 2.5, [50,50,50], false, a bare "
            "word is a string), applied after --config and before its checks. plant.* is the simulated vehicle, "
            "model.* what the controller believes")


def _add_set(p, what: str = "") -> None:
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", dest="overrides",
                   help=SET_HELP + what)


MISSION_HELP = ("what to fly: a built-in mission (paper, hover, figure8, square) or a mission TOML file (default: "
                "[scenario] mission, paper). Positions are relative to where the vehicle starts (the paper's are "
                "absolute); the mission is checked against [limits] before it flies")


def _add_mission(p, what: str = "") -> None:
    p.add_argument("--mission", metavar="NAME|FILE", default=None, help=MISSION_HELP + what)


def _add_service_args(svc) -> None:
    from .control.registry import CONTROLLERS
    from .service import OUTPUTS

    svc.add_argument("--udp", type=int, default=None, metavar="PORT",
                     help=f"listen for the vehicle on UDP PORT (default {DEFAULT_UDP_PORT}; PX4 SITL's offboard API "
                          "port is 14540, simbridge and QGC-style links use 14550). With --sim and no --udp, a taken "
                          "default port (a ground station listening there) moves both ends to a free one, said on "
                          "stderr")
    svc.add_argument("--host", default="127.0.0.1", help="address to listen on (default %(default)s)")
    svc.add_argument("--sim", action="store_true", help="first start the built-in vehicle (simbridge) on that port")
    svc.add_argument("--lockstep", action="store_true",
                     help="lockstep with the built-in sim: it advances one control period per setpoint "
                          "(deterministic, faster than real time)")
    svc.add_argument("--personality", choices=("px4", "ardupilot"), default="px4",
                     help="personality of the built-in sim with --sim (default %(default)s)")
    svc.add_argument("--sim-args", action="append", default=[], metavar="ARGS",
                     help="with --sim: more simbridge arguments, split as a shell would (repeatable), e.g. "
                          "--sim-args='--loss 0.1 --delay-ms 20 --seed 1' (the link's faults)")
    svc.add_argument("--config", default=str(DEFAULT_CONFIG), help="TOML configuration (default: %(default)s)")
    _add_set(svc, "; with --sim the built-in vehicle gets the same")
    svc.add_argument("--output", choices=OUTPUTS, default="attitude",
                     help="attitude: SET_ATTITUDE_TARGET q + thrust (PX4 >= 1.14, ArduPilot); rates: body rates "
                          "from the APPC attitude loop + thrust; torque: the paper's full cascade, thrust + "
                          "torques by SET_ACTUATOR_CONTROL_TARGET (simbridge, PX4 <= 1.13). Default %(default)s")
    svc.add_argument("--controller", choices=CONTROLLERS, default="ssnn-appc",
                     help="controller to fly (default %(default)s)")
    svc.add_argument("--duration", type=float, metavar="S", help="flight seconds after offboard entry "
                                                                  "(default: the scenario's, 60)")
    svc.add_argument("--control-rate", type=float, metavar="HZ",
                     help="in lockstep: the control period of sim and controller (default 1 / the scenario dt = "
                          "1000 Hz). In real time the controller steps once per fresh state message; it asks the "
                          "vehicle for ATTITUDE and LOCAL_POSITION_NED at [service] state_rate_hz (1000 Hz), lower "
                          "on a refusal (x0.8, down to min_state_rate_hz), and flies on the rate it then measures. "
                          "Before arming a real autopilot it waits for its EKF and local position ([service] "
                          "ready_timeout_s, 120 s) and retries arming while prearm checks settle (arm_timeout_s)")
    svc.add_argument("--out", metavar="DIR", help="run folder (default runs/flight-<time>)")
    svc.add_argument("--sysid", type=int, help="fly this system id (default: the one autopilot that answers; "
                                               "with --sim also the sim's sysid)")
    svc.add_argument("--vehicle", metavar="NAME", help="Zenoh vehicle name (default vehicle<sysid>)")
    svc.add_argument("--vehicle-address", metavar="HOST:PORT",
                     help="fly only the autopilot that sends from HOST:PORT (nothing else on the port is even "
                          "asked). Without it the service listens 1.5 s after the first autopilot answers and "
                          "refuses to choose if two did (one may be an impostor), naming both; --sim pins its own")
    svc.add_argument("--signing-key", metavar="FILE",
                     help="MAVLink 2 signing key file: exactly 32 raw bytes or 64 hex digits (anything else is an "
                          "error; a warning if others can read it). Both sides use the same")
    svc.add_argument("--signing-passphrase", metavar="FILE",
                     help="MAVLink 2 signing with a passphrase instead: FILE holds one line of at least 8 "
                          "characters, the key is sha256(passphrase) (as MAVProxy's signing setup)")
    svc.add_argument("--zenoh-config", metavar="FILE", help="Zenoh JSON5 session config "
                                                            "(default configs/zenoh.json5: loopback, no multicast)")
    svc.add_argument("--no-zenoh", action="store_true", help="do not publish on Zenoh")
    svc.add_argument("--land", action="store_true", help="at the end, request LAND instead of hold")
    svc.add_argument("--no-tlog", action="store_true", help="write no flight.tlog (by default it is written, "
                                                            "capped at [service] tlog_max_mb)")
    _add_mission(svc, "; at its land marker the service hands the vehicle to the autopilot's LAND")
    svc.add_argument("--accept-commands", action="store_true",
                     help="take live commands on Zenoh: a GET on the exact key <prefix>/<vehicle>/cmd/goto, hover, "
                          "mission, land or abort with a JSON payload (a wildcard read never runs one; numbers "
                          "bounded). The default session authenticates nobody: on a shared network use "
                          "configs/zenoh-router-secure.json5 and zenoh-client-secure.json5 (docs/zenoh-security.md)")
    svc.add_argument("--quiet", action="store_true", help="print only the final table and errors")


def _add_simulate(sub) -> None:
    from .control.registry import CONTROLLERS

    s = sub.add_parser("simulate", help="fly the paper scenario offline and write a run folder",
                       description="Step the paper's plant (eq. 1-4) and a controller together at the scenario's "
                                   "fixed step (1 ms), with the disturbance (65) and reference (64). Writes "
                                   "DIR/summary.json, DIR/controller.csv and DIR/config.json and prints a table.")
    s.add_argument("--config", default=str(DEFAULT_CONFIG), help="TOML configuration (default: %(default)s)")
    _add_set(s)
    s.add_argument("--controller", choices=CONTROLLERS, default="ssnn-appc",
                   help="ssnn-appc (the paper's), rbf (fixed 21-neuron RBF), none (APPC without a network), "
                        "ft-do (the paper's finite-time disturbance-observer baseline), px4-pos (PX4's own position, "
                        "attitude and rate controllers with their stock gains: the yardstick). Default: %(default)s")
    s.add_argument("--duration", type=float, metavar="S",
                   help="simulated seconds (default: until the mission ends, else the config's duration_s, 60)")
    _add_mission(s)
    s.add_argument("--out", metavar="DIR", help="run folder (default: a new runs/<controller>-<date>-<time>, "
                                                "printed; an existing DIR is written over)")
    s.add_argument("--quiet", action="store_true", help="no progress display")
    s.add_argument("--json", action="store_true", help="print the summary as JSON instead of a table")


def _add_compare(sub) -> None:
    from .control.registry import CONTROLLERS

    c = sub.add_parser("compare", help="simulate every controller on the same scenario; print the table",
                       description="Runs ssnn-appc, rbf, none, ft-do and px4-pos with the same configuration and "
                                   "limits.")
    c.add_argument("--config", default=str(DEFAULT_CONFIG), help="TOML configuration (default: %(default)s)")
    _add_set(c, "; the same for every controller")
    c.add_argument("--duration", type=float, metavar="S",
                   help="simulated seconds (default: until the mission ends, else the config's duration_s)")
    _add_mission(c)
    c.add_argument("--out", default="runs/compare", metavar="DIR", help="parent folder (default: %(default)s)")
    c.add_argument("--controllers", nargs="+", choices=CONTROLLERS, default=list(CONTROLLERS))
    c.add_argument("--markdown", action="store_true", help="print the table as Markdown (for docs/results/comparison.md)")
    c.add_argument("--quiet", action="store_true", help="no progress display")


WAIT_HELP = ("when nothing answers at the Zenoh endpoint yet (started before the service), try again for up to S "
             "seconds, with a progress line (default %(default)s; 0: fail at once)")


def _add_watch(sub) -> None:
    w = sub.add_parser("watch", help="terminal dashboard of every vehicle on Zenoh",
                       description="Subscribes to <prefix>/** and shows each vehicle's live state.")
    w.add_argument("--connect", default="tcp/127.0.0.1:7447", help="Zenoh endpoint (default %(default)s)")
    w.add_argument("--zenoh-config", metavar="FILE", help="Zenoh JSON5 session config instead of --connect")
    w.add_argument("--router", action="store_true",
                   help="be the router that several services connect to (listen on --connect's endpoint)")
    w.add_argument("--prefix", default="ssnn_appc", help="key prefix (default %(default)s)")
    w.add_argument("--wait", type=float, default=300.0, metavar="S", help=WAIT_HELP)
    w.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: until Ctrl-C)")
    w.add_argument("--once", action="store_true", help="print one plain snapshot after --duration (default 2 s) "
                                                       "and exit")


SWEEP_DESCRIPTION = """Run a study: every cell of SPEC.toml (the product of its axes, for each controller and repeat)
is flown offline by the same code as `simulate`, on a local process pool (--workers) or a Dask cluster (--dask).

The spec ([sweep] config, mission, duration_s, controllers, repeats, seed, repeat_seeds, set, map; [[axis]] key
with values = [...], range = {start, stop, num|step} or random = {low, high, n, seed, log}) is described in
offboard/sweep/spec.py and docs/sweep.md; configs/sweeps/robustness.toml is an example.

Writes OUT/results.csv (one row per run: the cell's values, the summary's figures, an error column), appended as
each run finishes, and when every cell has a row OUT/outcome_map.png, OUT/rms.png and OUT/digest.md. Rerunning the
same command skips the cells already in the table (keyed by a hash of their resolved values) and runs failed cells
again; Ctrl-C keeps every row written. Exit status: 0 all cells ran, 1 some cells failed (recorded, see the
digest), 2 a bad spec or --dask trouble, 130 interrupted (rerun to resume)."""


def _add_sweep(sub) -> None:
    s = sub.add_parser("sweep", help="run a study: a grid of offline runs, locally or on a Dask cluster",
                       description=SWEEP_DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    s.add_argument("spec", metavar="SPEC.toml", help="the sweep spec")
    s.add_argument("--out", metavar="DIR", help="output folder (default runs/sweep-<name of the spec>)")
    s.add_argument("--workers", type=int, metavar="N",
                   help="local worker processes (default: the core count); ignored with --dask")
    s.add_argument("--dask", metavar="ADDRESS",
                   help="run on the Dask cluster whose scheduler is at ADDRESS (e.g. tcp://127.0.0.1:8786) instead "
                        "of locally; needs dask.distributed (pip install '.[dask]') and this package on the workers")
    s.add_argument("--mcap", action="store_true", help="also write OUT/runs/<key>/flight.mcap for every run")
    s.add_argument("--no-figures", action="store_true", help="write the table only")
    s.add_argument("--quiet", action="store_true", help="no progress bar")


def _add_foxglove(sub) -> None:
    f = sub.add_parser(
        "foxglove", help="serve every vehicle on Zenoh to Foxglove (WebSocket), live",
        description="Subscribe to <prefix>/** on Zenoh and serve each vehicle's pose (frame transform world -> "
                    "<vehicle>), reference and path, envelopes (e, +rho, -rho per axis), neuron counts, "
                    "saturation and setpoints over the Foxglove WebSocket protocol (foxglove-sdk), on loopback. "
                    "In Foxglove: Open connection > Foxglove WebSocket > ws://127.0.0.1:8765, then import the "
                    "layout docs/foxglove-layout.json. Every run folder also holds flight.mcap with the same "
                    "channels (File > Open).")
    f.add_argument("--port", type=int, default=8765, help="WebSocket port (default %(default)s; 0: any free one)")
    f.add_argument("--host", default="127.0.0.1", help="address to serve on (default %(default)s: loopback only)")
    f.add_argument("--connect", default="tcp/127.0.0.1:7447", help="Zenoh endpoint to connect to as a client "
                                                                  "(default %(default)s, the service's)")
    f.add_argument("--zenoh-config", metavar="FILE", help="Zenoh JSON5 session config instead of --connect")
    f.add_argument("--prefix", default="ssnn_appc", help="key prefix (default %(default)s)")
    f.add_argument("--wait", type=float, default=300.0, metavar="S", help=WAIT_HELP)
    f.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: until Ctrl-C)")
    f.add_argument("--quiet", action="store_true", help="print only the address and the final count")
    f.add_argument("--write-layout", metavar="FILE", help="write the Foxglove layout of these channels to FILE "
                                                          "(docs/foxglove-layout.json is the one for vehicle1) and "
                                                          "exit")
    f.add_argument("--vehicle", default="vehicle1", help="the vehicle --write-layout is for (default %(default)s)")


def _sweep(args) -> int:
    from .sweep import SweepOptions, run_sweep, summary_line

    if args.workers is not None and args.workers < 1:
        print("error: --workers must be >= 1", file=sys.stderr)
        return 2
    res = run_sweep(SweepOptions(spec=Path(args.spec), out=Path(args.out) if args.out else None,
                                 workers=args.workers, dask=args.dask, mcap=args.mcap, quiet=args.quiet,
                                 figures=not args.no_figures))
    print(summary_line(res))
    for path in res.written:
        print(f"written: {path}")
    if res.interrupted:
        print("interrupted: every finished run is in the table; rerun the same command to resume", file=sys.stderr)
        return 130
    return 0 if all(r.ok for r in res.rows) and res.complete else 1


class _StopFlag:
    """First Ctrl-C asks the run to stop and keep its data; a second one aborts."""

    def __init__(self):
        self.stop = False

    def __call__(self) -> bool:
        return self.stop

    def install(self):
        if _START_UP_SIGINT:  # a Ctrl-C in the imports whose KeyboardInterrupt was lost: abort now
            raise KeyboardInterrupt

        def handler(signum, frame):
            if self.stop:
                raise KeyboardInterrupt
            self.stop = True
            print("\nstopping after this step (Ctrl-C again to abort)...", file=sys.stderr)

        signal.signal(signal.SIGINT, handler)
        return self


def _simulate(cfg, controller: str, duration, out, quiet: bool, mission=None) -> dict:
    from .runlog import write_run
    from .sim import run_simulation

    stop = _StopFlag().install()
    res = run_simulation(cfg, controller, duration, progress=not quiet, should_stop=stop, mission=mission)
    if res.stop_reason and len(res.time_s) <= 1:  # Ctrl-C in the start-up (the compile): nothing flown, no folder
        raise KeyboardInterrupt
    out_dir = Path(out) if out else new_run_dir(Path("runs"), controller)  # never another run's folder
    summary = write_run(res, out_dir, _flight_mcap)
    summary["run_dir"] = str(out_dir)
    if res.stop_reason:
        print(f"note: {res.stop_reason}; the partial run was written", file=sys.stderr)
    return summary


def _flight_mcap(res, out_dir: Path) -> dict:
    """flight.mcap of a run folder (``runlog.write_run``'s recording), Foxglove imported only when one is written."""
    from .foxglove.record import record_run_folder

    return record_run_folder(res, out_dir)


def _mission(args, cfg):
    """--mission, else the config's [scenario] mission, loaded (ConfigError for a bad name or file)."""
    from .mission import load_mission

    return load_mission(args.mission or cfg.scenario.mission)


def _service_options(args):
    """The service's options from its command line (no command)."""
    from .service import ServiceOptions

    return ServiceOptions(
        udp_port=args.udp if args.udp is not None else DEFAULT_UDP_PORT, auto_port=args.sim and args.udp is None,
        host=args.host, config=Path(args.config), overrides=tuple(args.overrides),
        output=args.output,
        controller=args.controller, duration_s=args.duration, out_dir=Path(args.out) if args.out else None,
        sysid=args.sysid, vehicle=args.vehicle, vehicle_address=args.vehicle_address, signing_key=Path(args.signing_key) if args.signing_key else None,
        signing_passphrase=Path(args.signing_passphrase) if args.signing_passphrase else None,
        zenoh_config=Path(args.zenoh_config) if args.zenoh_config else None, no_zenoh=args.no_zenoh,
        sim=args.sim, lockstep=args.lockstep, sim_personality=args.personality,
        sim_args=[a for text in args.sim_args for a in shlex.split(text)],
        control_rate_hz=args.control_rate, quiet=args.quiet, land_on_exit=args.land,
        mission=args.mission, accept_commands=args.accept_commands, no_tlog=args.no_tlog,
        recording=_flight_mcap)


def _simplex_figure(run_dir: Path) -> None:
    """After a flight: the Simplex switch's figure into the run folder (figures/simplex_switch.png) when there was a
    switch; a figure never fails a flight that has already been written."""
    try:
        from .report import simplex_story

        path = simplex_story(run_dir)
    except Exception as exc:  # noqa: BLE001
        print(f"[offboard] simplex: no figure ({exc})", file=sys.stderr)
        return
    if path is not None:
        print(f"[offboard] simplex: figure {path}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    from .config import ConfigError, load_config
    from .mission import MissionError

    args = _parser().parse_args(argv)
    try:
        if args.command == "simulate":
            from .runlog import format_table

            cfg = load_config(args.config, args.overrides)
            summary = _simulate(cfg, args.controller, args.duration, args.out, args.quiet, _mission(args, cfg))
            if args.json:
                print(json.dumps(summary, indent=2))
            else:
                print(format_table([summary]))
                print(f"run folder: {summary['run_dir']}  (figures: python -m offboard report {summary['run_dir']})")
            # 1 for a run that stopped early or went non-finite (issue 21: summary.json ran_to_end, before it
            # "completed"); how it flew (lost or not) is the summary's outcome, not the exit code
            return 0 if summary["ran_to_end"] and not summary["nonfinite"] else 1
        if args.command == "report":
            from .report import report_command

            return report_command(args.run_dir, args.out, args.compare)
        if args.command == "compare":
            from .runlog import format_table

            cfg = load_config(args.config, args.overrides)
            mission = _mission(args, cfg)
            summaries = []
            for name in args.controllers:
                summaries.append(_simulate(cfg, name, args.duration, Path(args.out) / name, args.quiet, mission))
            table = format_table(summaries, markdown=args.markdown)
            print(table)
            Path(args.out, "comparison.md").write_text(format_table(summaries, markdown=True) + "\n")
            print(f"written: {Path(args.out) / 'comparison.md'}")
            return 0
        if args.command == "sweep":
            return _sweep(args)
        if args.command == "foxglove" and args.write_layout:
            from .foxglove.layout import layout_json

            Path(args.write_layout).write_text(layout_json(args.vehicle))
            print(f"written: {args.write_layout}")
            return 0
        if args.command == "foxglove":
            from .foxglove.bridge import foxglove_command

            return foxglove_command(args)
        if args.command == "watch":
            from .watch import watch_command

            return watch_command(args)
        from .service import run_service

        return run_service(_service_options(args), after=_simplex_figure)
    except (ConfigError, MissionError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        from .sweep import ExecutorError

        if not isinstance(exc, ExecutorError):
            raise
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("aborted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt:  # Ctrl-C before main's own handling (the imports): no traceback either
        print("aborted", file=sys.stderr)
        sys.exit(130)
