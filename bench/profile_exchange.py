"""Profile one lockstep flight on both ends (issue 19, docs/results/estimate.md "Speed"; not a test).

The service and the simbridge it starts each run under cProfile (a ``sitecustomize`` hook on PYTHONPATH, active
only with OFFBOARD_PROFILE_DIR set; each process dumps ``<pid>.prof`` on exit), x500.toml, torque, figure8, the
realistic estimate at ``--rate`` Hz, lockstep. Prints the top functions of each process by own time.

    python bench/profile_exchange.py [--rate 250] [--top 25]
"""

from __future__ import annotations

import argparse
import os
import pstats
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import ROOT, run_service, service_cmd  # noqa: E402

HOOK = '''import os
if os.environ.get("OFFBOARD_PROFILE_DIR"):
    import atexit, cProfile
    _p = cProfile.Profile()
    _p.enable()
    def _dump():
        _p.disable()
        _p.dump_stats(os.path.join(os.environ["OFFBOARD_PROFILE_DIR"], f"{os.getpid()}.prof"))
    atexit.register(_dump)
'''


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rate", type=float, default=250.0)
    ap.add_argument("--top", type=int, default=25)
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="offboard-profile-") as tmp:
        hook, out = Path(tmp) / "hook", Path(tmp) / "prof"
        hook.mkdir()
        out.mkdir()
        (hook / "sitecustomize.py").write_text(HOOK)
        extra = ["--config", ROOT / "configs" / "airframes" / "x500.toml", "--mission", "figure8", "--set",
                 f"noise.state_rate_hz={a.rate:g}", "--set", "service.connect_timeout_s=120"]
        env = {"OFFBOARD_PROFILE_DIR": str(out),
               "PYTHONPATH": os.pathsep.join([str(hook), str(ROOT)] + [p for p in [os.environ.get("PYTHONPATH")] if p])}
        s = run_service(service_cmd(Path(tmp) / "run", "torque", lockstep=True, extra=extra), env=env)
        print(f"{s['setpoints_sent']} exchanges, {s['wall_s']:.1f} s wall (profiled), "
              f"{s['realtime_factor']:.2f}x real time")
        for f in sorted(out.glob("*.prof")):
            print(f"\n== process {f.stem}")
            pstats.Stats(str(f), stream=sys.stdout).sort_stats("tottime").print_stats(a.top)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
