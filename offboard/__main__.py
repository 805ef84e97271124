"""Command line: ``python -m offboard <command>``.

Commands:
  simulate   fly the paper scenario offline (plant + controller in one process, no networking)
  report     draw the paper's figures 5-12 from a run folder
  compare    simulate all four controllers on the same scenario and print/write the comparison table
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
from pathlib import Path

DEFAULT_CONFIG = Path(__file__).resolve().parents[1] / "configs" / "paper.toml"


def _parser() -> argparse.ArgumentParser:
    from .sim import CONTROLLERS

    p = argparse.ArgumentParser(
        prog="python -m offboard",
        description="SSNN-APPC offboard controller (Liu et al., IEEE Access 2023): offline simulation, reports, "
                    "and (later) the MAVLink offboard service.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="examples:\n"
               "  python -m offboard simulate --config configs/paper.toml --out runs/paper\n"
               "  python -m offboard simulate --controller ft-do --duration 20 --out runs/ftdo\n"
               "  python -m offboard report runs/paper --compare runs/ftdo\n"
               "  python -m offboard compare --out runs/compare --markdown\n")
    p.add_argument("--udp", type=int, metavar="PORT",
                   help="run the MAVLink offboard service on this UDP port (not available yet: issue 4)")
    sub = p.add_subparsers(dest="command", metavar="command")

    s = sub.add_parser("simulate", help="fly the paper scenario offline and write a run folder",
                       description="Step the paper's plant (eq. 1-4) and a controller together at the scenario's "
                                   "fixed step (1 ms), with the disturbance (65) and reference (64). Writes "
                                   "DIR/summary.json, DIR/controller.csv and DIR/config.json and prints a table.")
    s.add_argument("--config", default=str(DEFAULT_CONFIG), help="TOML configuration (default: %(default)s)")
    s.add_argument("--controller", choices=CONTROLLERS, default="ssnn-appc",
                   help="ssnn-appc (the paper's), rbf (fixed 21-neuron RBF), none (APPC without a network), "
                        "ft-do (the paper's finite-time disturbance-observer baseline). Default: %(default)s")
    s.add_argument("--duration", type=float, metavar="S", help="simulated seconds (default: the config's, 60)")
    s.add_argument("--out", metavar="DIR", help="run folder (default: runs/<controller>)")
    s.add_argument("--quiet", action="store_true", help="no progress display")
    s.add_argument("--json", action="store_true", help="print the summary as JSON instead of a table")

    r = sub.add_parser("report", help="draw the paper's figures (5-12) from a run folder",
                       description="Read DIR/controller.csv and DIR/summary.json and write PNG figures.")
    r.add_argument("run_dir", metavar="DIR")
    r.add_argument("--out", metavar="OUT", help="figure folder (default: DIR/figures)")
    r.add_argument("--compare", nargs="*", default=[], metavar="DIR2",
                   help="other run folders to overlay (figures 13-14, e.g. the ft-do baseline)")

    c = sub.add_parser("compare", help="simulate every controller on the same scenario; print the table",
                       description="Runs ssnn-appc, rbf, none and ft-do with the same configuration and limits.")
    c.add_argument("--config", default=str(DEFAULT_CONFIG), help="TOML configuration (default: %(default)s)")
    c.add_argument("--duration", type=float, metavar="S", help="simulated seconds (default: the config's)")
    c.add_argument("--out", default="runs/compare", metavar="DIR", help="parent folder (default: %(default)s)")
    c.add_argument("--controllers", nargs="+", choices=CONTROLLERS, default=list(CONTROLLERS))
    c.add_argument("--markdown", action="store_true", help="print the table as Markdown (for the README)")
    c.add_argument("--quiet", action="store_true", help="no progress display")
    return p


class _StopFlag:
    """First Ctrl-C asks the run to stop and keep its data; a second one aborts."""

    def __init__(self):
        self.stop = False

    def __call__(self) -> bool:
        return self.stop

    def install(self):
        def handler(signum, frame):
            if self.stop:
                raise KeyboardInterrupt
            self.stop = True
            print("\nstopping after this step (Ctrl-C again to abort)...", file=sys.stderr)

        signal.signal(signal.SIGINT, handler)
        return self


def _simulate(cfg_path: str, controller: str, duration, out, quiet: bool) -> dict:
    from .config import load_config
    from .runlog import write_run
    from .sim import run_simulation

    cfg = load_config(cfg_path)
    stop = _StopFlag().install()
    res = run_simulation(cfg, controller, duration, progress=not quiet, should_stop=stop)
    out_dir = Path(out) if out else Path("runs") / controller
    summary = write_run(res, out_dir)
    summary["run_dir"] = str(out_dir)
    if res.stop_reason:
        print(f"note: {res.stop_reason}; the partial run was written", file=sys.stderr)
    return summary


def main(argv: list[str] | None = None) -> int:
    from .config import ConfigError

    args = _parser().parse_args(argv)
    try:
        if args.command == "simulate":
            from .runlog import format_table

            summary = _simulate(args.config, args.controller, args.duration, args.out, args.quiet)
            if args.json:
                print(json.dumps(summary, indent=2))
            else:
                print(format_table([summary]))
                print(f"run folder: {summary['run_dir']}  (figures: python -m offboard report {summary['run_dir']})")
            return 0 if summary["completed"] and not summary["nonfinite"] else 1
        if args.command == "report":
            from .report import report_command

            return report_command(args.run_dir, args.out, args.compare)
        if args.command == "compare":
            from .runlog import format_table

            summaries = []
            for name in args.controllers:
                summaries.append(_simulate(args.config, name, args.duration, Path(args.out) / name, args.quiet))
            table = format_table(summaries, markdown=args.markdown)
            print(table)
            Path(args.out, "comparison.md").write_text(format_table(summaries, markdown=True) + "\n")
            print(f"written: {Path(args.out) / 'comparison.md'}")
            return 0
        if args.udp is not None:
            print("error: the MAVLink offboard service (--udp) is not implemented yet (issue 4); "
                  "use 'python -m offboard simulate' for the offline closed loop", file=sys.stderr)
            return 2
        _parser().print_help()
        return 2
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("aborted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
