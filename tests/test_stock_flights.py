"""The service flies stock autopilots (issue 9): figure8 in lockstep through simbridge's stock inner loops (PX4 on
the x500, ArduCopter on the ArduPilot SITL quad), attitude output, from the ground to the autopilot's LAND and a
disarm, tracked. The full matrix (every airframe x personality x output, lockstep and real time) is in
docs/results/stock-loops.md, "Stock autopilot dynamics"; this is its representative subset."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from service_procs import Proc, free_port

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("frame, personality", [("x500_autopilot.toml", "px4"),
                                                ("ardupilot_quad_autopilot.toml", "ardupilot")])
def test_figure8_through_the_stock_inner_loop_is_tracked(tmp_path, frame, personality):
    args = ["--sim", "--lockstep", "--udp", free_port(), "--personality", personality, "--config",
            ROOT / "configs" / "airframes" / frame, "--output", "attitude", "--mission", "figure8",
            "--out", tmp_path / "run", "--no-zenoh"]
    with Proc("offboard", args, tmp_path, "service", timeout_s=500) as svc:
        code = svc.wait()
    err = svc.stderr
    assert code == 0, err[-3000:]
    # ArduCopter in lockstep: LAND ignores the service's setpoints, which still advance the sim's clock to the disarm
    assert "mission figure8 reached land" in err and "landed and disarmed" in err, err[-2000:]
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    # the overlays' 1.0 m floors: past the 0.5 m tracking tolerance at the t = 30 s jump ("degraded", docs/results/
    # stock-loops.md, "Fitting the autopilot it flies through"), never handed over or lost
    assert s["outcome"] in ("tracked", "degraded") and s["lost_at_s"] is None and not s["nonfinite"], s["outcome"]
    assert 50.0 < s["sim_s"] < 60.0, "flown to the land marker (53.7 s)"
    assert s["max_position_error_m"] < 1.0  # tracked's own bound; the measured figures are in docs/results/stock-loops.md
