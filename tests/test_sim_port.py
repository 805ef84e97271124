"""``--sim`` without ``--udp`` on a machine where the default port is taken (a ground station such as
QGroundControl listens on 14550): both ends move to a free loopback port and say so; an explicit ``--udp`` that is
taken stays an error naming the port."""

from __future__ import annotations

import json
import socket
import subprocess
import sys

from service_procs import ROOT, free_port

# the service run as `python -m offboard --sim ...` does, with the default port replaced by one this test holds
# (14550 itself may be in use by anyone on the machine, this test included)
RUN = """
import sys
from pathlib import Path
from offboard.service import ServiceOptions, run_service
sys.exit(run_service(ServiceOptions(udp_port=int(sys.argv[1]), auto_port=sys.argv[2] == "auto", sim=True,
                                    lockstep=True, output="torque", duration_s=0.5, no_zenoh=True, no_tlog=True,
                                    out_dir=Path(sys.argv[3]))))
"""


def _run(tmp_path, port: int, auto: bool):
    held = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    held.bind(("127.0.0.1", port))  # the "ground station"
    try:
        return subprocess.run([sys.executable, "-c", RUN, str(port), "auto" if auto else "given", str(tmp_path / "run")],
                              cwd=ROOT, capture_output=True, text=True, timeout=240)
    finally:
        held.close()


def test_a_taken_default_port_moves_both_ends_to_a_free_one(tmp_path):
    port = free_port()
    p = _run(tmp_path, port, auto=True)
    assert p.returncode == 0, p.stderr[-3000:]
    assert f"udp 127.0.0.1:{port} is taken" in p.stderr
    moved = p.stderr.split(" instead")[0].rsplit("udp 127.0.0.1:", 1)[1]
    assert int(moved) != port
    assert f"--udp {moved} " in p.stderr, "the built-in vehicle was told the new port"
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["ran_to_end"] and s["sim_s"] > 0.4


def test_a_taken_port_given_with_udp_is_an_error(tmp_path):
    port = free_port()
    p = _run(tmp_path, port, auto=False)
    assert p.returncode == 2
    assert f"cannot listen on udp 127.0.0.1:{port}" in p.stderr


def test_only_sim_without_udp_may_move():
    from offboard.__main__ import DEFAULT_UDP_PORT, _parser, _service_options

    def opts(*argv):
        o = _service_options(_parser().parse_args(list(argv)))
        return o.udp_port, o.auto_port

    assert opts("--sim") == (DEFAULT_UDP_PORT, True)
    assert opts("--sim", "--udp", "14551") == (14551, False)
    assert opts("--sim", "--udp", str(DEFAULT_UDP_PORT)) == (DEFAULT_UDP_PORT, False)  # asked for: an error if taken
    assert opts() == (DEFAULT_UDP_PORT, False)  # a real vehicle sends to the port it was told
