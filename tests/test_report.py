"""offboard.report: reading a run folder and drawing the paper's figures from a real (short) simulation."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from offboard.report import COMPARE_FIGURES, FIGURES, ReportError, load_run, main, make_report, report_command

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
CONFIG = Path(__file__).parents[1] / "configs/paper.toml"


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    """A 2 s ssnn-appc run written the way the lead's CLI writes it."""
    from offboard.config import load_config
    from offboard.sim import LOG_COLUMNS, run_simulation

    cfg = load_config(CONFIG)
    r = run_simulation(cfg, "ssnn-appc", 2.0, progress=False)
    d = tmp_path_factory.mktemp("run")
    np.savetxt(d / "controller.csv", r.log, delimiter=",", header=",".join(LOG_COLUMNS), comments="")
    summary = {"controller": "ssnn-appc", "duration_s": r.duration_s, "dt_s": r.dt_s,
               "limits": {"thrust_N": float(cfg.model.thrust_max_N),
                          "torque_N_m": [float(v) for v in cfg.model.torque_max_N_m]}}
    (d / "summary.json").write_text(json.dumps(summary))
    return d


def _assert_pngs(files, out: Path, names) -> None:
    assert {f.name for f in files} == set(names)
    for name in names:
        p = out / name
        assert p.is_file(), p
        data = p.read_bytes()
        assert len(data) > 1000, p
        assert data[:8] == PNG_MAGIC, p


def test_load_run_columns(run_dir):
    from offboard.sim import LOG_COLUMNS

    cols, summary = load_run(run_dir)
    assert list(cols) == LOG_COLUMNS
    assert summary["controller"] == "ssnn-appc"
    t = cols["t_s"]
    assert t[0] == 0.0 and 1.9 < t[-1] <= 2.0
    assert all(len(v) == len(t) for v in cols.values())


def test_make_report_without_summary_and_degenerate_columns(run_dir, tmp_path):
    """No summary.json; some columns all zero, some all NaN: still every figure, no crash."""
    d = tmp_path / "bare"
    d.mkdir()
    lines = (run_dir / "controller.csv").read_text().splitlines()
    header = lines[0].split(",")
    data = np.loadtxt(run_dir / "controller.csv", delimiter=",", skiprows=1)
    for name in ("d_hat_x", "wnorm_att", "rho_phi", "xi_psi"):
        data[:, header.index(name)] = np.nan
    for name in ("neurons_pos", "neurons_att", "eta_hat_x", "delta_u_f", "sat_f", "torque_demand_phi"):
        data[:, header.index(name)] = 0.0
    np.savetxt(d / "controller.csv", data, delimiter=",", header=",".join(header), comments="")
    cols, summary = load_run(d)
    assert summary == {} and np.isnan(cols["d_hat_x"]).all()
    out = tmp_path / "figs"
    files = make_report(d, out_dir=out)
    _assert_pngs(files, out, FIGURES)


def test_missing_folder_raises_with_path(tmp_path, capsys):
    missing = tmp_path / "no_such_run"
    with pytest.raises(ReportError, match="no_such_run"):
        load_run(missing)
    with pytest.raises(ReportError, match="no_such_run"):
        make_report(missing)
    assert issubclass(ReportError, ValueError)
    assert report_command(str(missing), None, []) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "no_such_run" in err


def test_malformed_csv(tmp_path):
    d = tmp_path / "bad"
    d.mkdir()
    with pytest.raises(ReportError, match="controller.csv"):
        load_run(d)
    (d / "controller.csv").write_text("t_s,pos_x\n0.0,1.0,2.0\n")
    with pytest.raises(ReportError, match="controller.csv"):
        load_run(d)
    (d / "controller.csv").write_text("t_s,pos_x\n0.0,abc\n")
    with pytest.raises(ReportError):
        load_run(d)
    (d / "controller.csv").write_text("t_s,pos_x\n")
    with pytest.raises(ReportError, match="no data"):
        load_run(d)
    (d / "controller.csv").write_text("t_s,pos_x\n0.0,1.0\n")
    (d / "summary.json").write_text("{not json")
    with pytest.raises(ReportError, match="summary.json"):
        load_run(d)


def test_main_all_figures_with_compare(run_dir, tmp_path, capsys):
    """`python -m offboard report DIR --compare DIR2`: every figure (Figs. 5-14) is a PNG, one line per file."""
    other = tmp_path / "baseline"
    shutil.copytree(run_dir, other, ignore=shutil.ignore_patterns("figures"))
    (other / "summary.json").write_text(json.dumps({"controller": "baseline"}))
    assert main([str(run_dir), "--compare", str(other)]) == 0
    printed = [Path(p) for p in capsys.readouterr().out.split()]
    out = run_dir / "figures"  # the default
    assert all(p.parent == out for p in printed)
    _assert_pngs(printed, out, FIGURES + COMPARE_FIGURES)
    assert main([str(tmp_path / "missing"), "--out", str(tmp_path / "x")]) == 2


def test_jump_time_from_config_json(tmp_path):
    from offboard.report import _Run

    t = np.arange(0.0, 40.0, 0.5)
    run = _Run(tmp_path, {"t_s": t}, {})
    assert run.jump_s() == 30.0  # the paper's, when nothing says otherwise
    (tmp_path / "config.json").write_text(json.dumps({"scenario": {"disturbance_jump_s": 12.5}}))
    assert _Run(tmp_path, {"t_s": t}, {}).jump_s() == 12.5
    (tmp_path / "config.json").write_text(json.dumps({"scenario": {"disturbance": False}}))
    assert _Run(tmp_path, {"t_s": t}, {}).jump_s() is None
    assert _Run(tmp_path / "none", {"t_s": t[:4]}, {}).jump_s() is None  # a 2 s run: no t = 30 s line
