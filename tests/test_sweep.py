"""The sweep (issue 12): spec errors, a tiny local sweep with a failing cell, interruption and resume from a separate
process, and the same spec on a loopback Dask LocalCluster giving the same numbers as the local pool."""

from __future__ import annotations

import os
import signal
import sys
import time
from pathlib import Path

import pytest

from conftest import PAPER
from offboard.config import ConfigError
from offboard.sweep import ResultsTable, SweepOptions, load_spec, run_sweep
from offboard.sweep.cells import make_cells
from service_procs import Proc, wait_for

# 1.5 s flights with the settle time at 0.5 s, so every run is judged; plant mass 2.0 flies, -1.0 fails its config
TINY = f"""
[sweep]
name = "tiny"
config = "{PAPER}"
mission = "hover"
duration_s = 1.5
controllers = ["ssnn-appc"]
set = ["outcome.settle_s=0.5"]

[[axis]]
key = "plant.mass_kg"
values = [2.0, -1.0]
"""


def _spec(tmp_path, text: str, name: str = "spec.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("change, message", [
    (('values = [2.0, -1.0]', 'values = []'), "the axis is empty"),
    (('values = [2.0, -1.0]', 'range = {start = 3.0, stop = 2.0, num = 2}'), "range stop 2.0 is below start"),
    (('values = [2.0, -1.0]', 'range = {start = 1.0, stop = 2.0, step = 0}'), "range step must be > 0"),
    (('values = [2.0, -1.0]', 'range = {start = 1.0, stop = 2.0}'), "exactly one of num or step"),
    (('values = [2.0, -1.0]', 'random = {low = 1.0, high = 1.0, n = 2}'), "random needs low < high"),
    (('key = "plant.mass_kg"', 'key = "plant.mass_lb"'), "[plant] has no key mass_lb"),
    (('duration_s = 1.5', 'duraton_s = 1.5'), "unknown key(s) duraton_s"),
    (('controllers = ["ssnn-appc"]', 'controllers = ["pid"]'), "controllers must be distinct names"),
    (('mission = "hover"', 'mission = "nowhere.toml"'), "unknown mission"),
    (('set = ["outcome.settle_s=0.5"]', 'set = ["outcome.settle_s=-1"]'), "the base config with [sweep] set"),
    (('name = "tiny"', 'name = "tiny"\nmap = ["model.mass_kg"]'), "map axis model.mass_kg is not an axis"),
    # a bad type, in the config loader's one wording (offboard.config.coerce_value)
    (('values = [2.0, -1.0]', 'random = {low = 1.0, high = 2.0, n = "two"}'), "random n must be an integer, got 'two'"),
    (('values = [2.0, -1.0]', 'random = {low = 1.0, high = 2.0, n = 2, log = 1}'), "random log must be true or false"),
    (('values = [2.0, -1.0]', 'range = {start = "1", stop = 2.0, num = 2}'), "start must be a finite number, got '1'"),
    (('duration_s = 1.5', 'duration_s = 1.5\nrepeats = 2.5'), "[sweep]: repeats must be an integer, got 2.5"),
    (('values = [2.0, -1.0]', 'values = [2.0]\nstep = 1'), "[[axis]] 1 has unknown key(s) step; known: key, "),
])
def test_a_bad_spec_is_a_one_line_error(tmp_path, capsys, change, message):
    from offboard.__main__ import main

    path = _spec(tmp_path, TINY.replace(*change))
    with pytest.raises(ConfigError, match=None) as err:
        load_spec(path)
    assert message in str(err.value) and "\n" not in str(err.value)
    assert str(err.value).startswith(f"{path}: "), "the spec file is named first"
    assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0]


def test_axes_ranges_and_random_samples_are_repeatable(tmp_path):
    text = TINY.replace('values = [2.0, -1.0]', 'random = {low = 1.8, high = 2.6, n = 3, seed = 4}') + """
[[axis]]
key = "model.thrust_max_N"
range = {start = 25, stop = 45, step = 10}
"""
    a, b = load_spec(_spec(tmp_path, text, "a.toml")), load_spec(_spec(tmp_path, text, "b.toml"))
    assert a.axes[0].values == b.axes[0].values and len(set(a.axes[0].values)) == 3
    assert all(1.8 <= v <= 2.6 for v in a.axes[0].values)
    assert a.axes[1].values == (25, 35, 45) and a.n_cells == 9
    keys = [c.key for c in make_cells(a)]
    assert keys == [c.key for c in make_cells(b)] and len(set(keys)) == 9  # the key is the values, not the file
    other = load_spec(_spec(tmp_path, text.replace("seed = 4", "seed = 5"), "c.toml"))
    assert other.axes[0].values != a.axes[0].values


def test_help_explains_the_sweep(capsys):
    from offboard.__main__ import main

    with pytest.raises(SystemExit) as ex:
        main(["sweep", "--help"])
    assert ex.value.code == 0
    out = capsys.readouterr().out
    for word in ("results.csv", "--workers", "--dask", "--mcap", "resume", "outcome_map.png", "digest.md"):
        assert word in out, word


def test_local_sweep_records_a_failing_cell_and_writes_its_outputs(tmp_path):
    res = run_sweep(SweepOptions(spec=_spec(tmp_path, TINY), out=tmp_path / "out", workers=2, quiet=True, mcap=True))
    assert res.complete and not res.interrupted and res.ran == 2
    ok, bad = res.rows
    assert ok.ok and ok.figures.outcome == "tracked" and ok.figures.simulated_s == pytest.approx(1.5)
    assert not bad.ok and "ConfigError" in bad.error and "mass and inertia must be > 0" in bad.error
    for name in ("results.csv", "outcome_map.png", "rms.png", "digest.md", "spec.toml"):
        assert (tmp_path / "out" / name).stat().st_size > 0, name
    digest = (tmp_path / "out" / "digest.md").read_text()
    assert "1 run(s) failed" in digest and "1.5 s, set by the spec's `duration_s`" in digest
    rows = ResultsTable(tmp_path / "out" / "results.csv", ["plant.mass_kg"]).read()
    assert [r.key for r in rows] == [ok.key, bad.key] and rows[0].figures == ok.figures
    mcap_reader = pytest.importorskip("mcap.reader")
    with open(tmp_path / "out" / "runs" / ok.key / "flight.mcap", "rb") as f:  # --mcap: the run's recording
        counts = mcap_reader.make_reader(f).get_summary().statistics.channel_message_counts
    assert sorted(counts.values())[-1] == 150  # 1.5 s at the log's 100 Hz
    assert not (tmp_path / "out" / "runs" / bad.key).exists()


def test_a_partial_last_line_is_dropped(tmp_path):
    res = run_sweep(SweepOptions(spec=_spec(tmp_path, TINY), out=tmp_path / "out", workers=1, quiet=True,
                                 figures=False))
    path = tmp_path / "out" / "results.csv"
    with open(path, "ab") as f:
        f.write(b"deadbeef,9,ssnn-appc,0,2.0,trac")  # a crash in the middle of a row's write
    rows = ResultsTable(path, ["plant.mass_kg"]).read()
    assert [r.key for r in rows] == [r.key for r in res.rows] and path.read_bytes().endswith(b"\n")


# a mission without an end: each run lasts [scenario] duration_s, which is the axis (a short and a longer cell)
ENDLESS = """
[[segment]]
kind = "takeoff"
altitude_m = 2.0

[[segment]]
kind = "hover"
duration_s = inf
"""


def test_interrupted_sweep_resumes_without_redoing_finished_cells(tmp_path):
    (tmp_path / "endless.toml").write_text(ENDLESS)
    text = (TINY.replace('mission = "hover"', 'mission = "endless.toml"').replace("duration_s = 1.5\n", "")
            .replace('"plant.mass_kg"', '"scenario.duration_s"').replace("[2.0, -1.0]", "[1.0, 15.0]"))
    spec, out = _spec(tmp_path, text), tmp_path / "out"
    table = out / "results.csv"
    args = ["sweep", spec, "--out", out, "--workers", 1]
    with Proc("offboard", args, tmp_path, "sweep1", timeout_s=120) as first:
        assert wait_for(lambda: table.exists() and table.read_text().count("\n") >= 2, 60.0), first.stderr
        first.interrupt()  # the 15 s flight is in the air
        code = first.wait(30)
    assert code == 130, first.stderr
    assert "rerun the same command to resume" in first.stderr
    rows = ResultsTable(table, ["scenario.duration_s"]).read()
    assert len(rows) == 1 and rows[0].figures.simulated_s == pytest.approx(1.0)
    with Proc("offboard", args, tmp_path, "sweep2", timeout_s=120) as second:
        assert second.wait(120) == 0, second.stderr
    assert "1 done before, 1 to run" in second.stderr and "ran 1, skipped 1 done" in second.stdout
    after = ResultsTable(table, ["scenario.duration_s"]).read()
    assert [r.figures.simulated_s for r in after] == [pytest.approx(1.0), pytest.approx(15.0)]
    assert after[0] == rows[0], "the finished cell was not run again"
    assert (out / "outcome_map.png").exists()
    from offboard.sweep.run import invocations

    calls = invocations(out)
    assert [(c.ran, c.skipped, c.interrupted) for c in calls] == [(1, 0, True), (1, 1, False)]
    assert "ran 1, skipped 0, interrupted" in (out / "digest.md").read_text()


def test_dask_without_dask_installed_is_a_clear_error(tmp_path, monkeypatch):
    from offboard.sweep import ExecutorError

    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    with pytest.raises(ExecutorError, match=r"--dask needs dask.distributed"):
        run_sweep(SweepOptions(spec=_spec(tmp_path, TINY), out=tmp_path / "out", dask="tcp://127.0.0.1:1",
                               quiet=True))


def _ended(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def test_dask_gives_the_numbers_of_the_local_pool(tmp_path):
    distributed = pytest.importorskip("distributed")
    spec = _spec(tmp_path, TINY)
    local = run_sweep(SweepOptions(spec=spec, out=tmp_path / "local", workers=2, quiet=True, figures=False))
    cluster = distributed.LocalCluster(host="127.0.0.1", dashboard_address=None, n_workers=1, threads_per_worker=1,
                                       processes=True, silence_logs=40)
    pids = []
    try:
        with distributed.Client(cluster) as client:
            pids = list(client.run(os.getpid).values())
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        remote = run_sweep(SweepOptions(spec=spec, out=tmp_path / "dask", dask=cluster.scheduler_address,
                                        quiet=True, figures=False))
    finally:
        cluster.close(timeout=30)
    end = time.monotonic() + 10
    while not all(_ended(p) for p in pids) and time.monotonic() < end:
        time.sleep(0.1)
    for p in pids:  # the cluster ended its workers; if one is left, end it by its PID
        if not _ended(p):
            os.kill(p, signal.SIGKILL)
    assert pids and remote.executor.startswith("dask") and remote.complete
    assert [r.key for r in remote.rows] == [r.key for r in local.rows]
    assert [r.figures for r in remote.rows] == [r.figures for r in local.rows]  # every figure, to the last digit
    assert [r.error for r in remote.rows] == [r.error for r in local.rows]
    assert local.rows[0].figures.rms_position_10_30_m is None and local.rows[0].figures.max_position_error_m > 0


@pytest.mark.parametrize("path", sorted((Path(__file__).resolve().parents[1] / "configs" / "sweeps").glob("*.toml")),
                         ids=lambda p: p.stem)
def test_every_shipped_spec_loads_and_every_cell_resolves(path):
    """What a user runs from configs/sweeps/ loads, and each of its cells' configs resolves (a wrong key or value
    in a cell would otherwise be only that run's error, found after the others had flown)."""
    import itertools

    from offboard.config import config_from_dict
    from offboard.config import toml_literal

    spec = load_spec(path)
    seeds = tuple(f"{k}={spec.seed}" for k in spec.repeat_seeds)
    n = 0
    for values in itertools.product(*(a.values for a in spec.axes)):  # the controllers and repeats change no key
        config_from_dict(spec.config_document, str(spec.config), spec.fixed + tuple(
            f"{a.key}={toml_literal(v)}" for a, v in zip(spec.axes, values)) + seeds)
        n += 1
    assert n >= 1


def test_a_stop_inside_a_held_block_waits_for_its_end():
    """The sweep's row and its count are written together (offboard/sweep/run.py ``_Signals.holding``): a fresh
    clone's CI once had the interrupt land between them, and the invocation record said "ran 0" beside its row."""
    from offboard.sweep.run import _Signals

    done, before = [], signal.getsignal(signal.SIGINT)
    signals = _Signals()
    with pytest.raises(KeyboardInterrupt):
        with signals:
            with signals.holding():
                os.kill(os.getpid(), signal.SIGINT)
                done.append("row")
                done.append("count")  # both run before the stop is raised
            done.append("after")  # never reached: the stop comes at the block's end
    assert done == ["row", "count"]
    assert signal.getsignal(signal.SIGINT) is before  # the handler it replaced is back
