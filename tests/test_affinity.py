"""Lockstep on one CPU (issue 11, offboard/service/affinity.py): the CPU chosen is the idlest allowed one, the
built-in vehicle and the flight loop's thread are pinned to it and the thread gets its CPUs back; a lockstep flight
flies the same bits pinned or not."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from offboard.service import affinity
from service_procs import Proc, free_port

linux_only = pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="no CPU affinity on this OS")


def _fake_stat(monkeypatch, samples, here):
    it = iter(samples)
    monkeypatch.setattr(affinity, "_idle_ticks", lambda: next(it))
    monkeypatch.setattr(affinity, "current_cpu", lambda: here)
    monkeypatch.setattr(affinity.time, "sleep", lambda s: None)


def test_the_idlest_allowed_cpu_is_chosen(monkeypatch):
    _fake_stat(monkeypatch, [{0: 100, 1: 100, 2: 100}, {0: 101, 1: 109, 2: 120}], here=0)
    assert affinity.idlest_cpu({0, 1, 2}) == 2
    _fake_stat(monkeypatch, [{0: 100, 1: 100, 2: 100}, {0: 101, 1: 109, 2: 120}], here=0)
    assert affinity.idlest_cpu({0, 1}) == 1  # CPU 2 is not allowed


def test_the_two_idlest_cpus_for_a_split(monkeypatch):
    _fake_stat(monkeypatch, [{0: 100, 1: 100, 2: 100}, {0: 101, 1: 109, 2: 120}], here=0)
    assert affinity.idlest_cpus({0, 1, 2}, 2) == [2, 1]
    _fake_stat(monkeypatch, [{0: 0, 1: 0, 2: 0}, {0: 10, 1: 10, 2: 10}], here=2)
    assert affinity.idlest_cpus({0, 1, 2}, 2) == [2, 0], "a tie: the current CPU, then the lowest"
    _fake_stat(monkeypatch, [{}, {}], here=1)
    assert affinity.idlest_cpus({0, 1}, 5) == [1, 0], "no data: the current CPU first; at most the allowed ones"


def test_a_tie_keeps_the_current_cpu_and_no_data_falls_back(monkeypatch):
    _fake_stat(monkeypatch, [{0: 0, 1: 0}, {0: 10, 1: 10}], here=1)
    assert affinity.idlest_cpu({0, 1}) == 1
    _fake_stat(monkeypatch, [{}, {}], here=7)  # no /proc/stat; the current CPU is not allowed
    assert affinity.idlest_cpu({2, 3}) == 2


@linux_only
def test_the_pair_is_pinned_and_the_thread_gets_its_cpus_back():
    before = os.sched_getaffinity(0)
    if len(before) < 2:
        pytest.skip("one CPU: nothing to share")
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        with affinity.CpuShare(child.pid) as share:
            assert share.cpu in before and share.why == ""
            assert os.sched_getaffinity(child.pid) == {share.cpu}
            assert os.sched_getaffinity(0) == {share.cpu}
        assert os.sched_getaffinity(0) == before
    finally:
        child.kill()
        child.wait(10)


@linux_only
def test_a_split_pins_the_pair_to_two_cpus_and_the_thread_gets_its_cpus_back():
    before = os.sched_getaffinity(0)
    assert affinity.can_split() == (len(before) >= 2)
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        with affinity.CpuSplit(child.pid) as split:
            if len(before) < 2:
                assert split.cpus is None and "fewer than two" in split.why
                return
            assert split.why == "" and not affinity.can_split(), "this thread now has one CPU"
            mine, sims = split.cpus
            assert mine != sims and {mine, sims} <= before and split.cpu == mine
            assert os.sched_getaffinity(child.pid) == {sims}
            assert os.sched_getaffinity(0) == {mine}
        assert os.sched_getaffinity(0) == before
    finally:
        child.kill()
        child.wait(10)


def _flight(tmp_path, name: str, cpu: str) -> dict:
    args = ["--sim", "--lockstep", "--udp", free_port(), "--output", "torque", "--duration", 4, "--out",
            tmp_path / name, "--no-zenoh", "--set", f"service.lockstep_cpu={cpu}"]
    with Proc("offboard", args, tmp_path, name, timeout_s=300) as svc:
        assert svc.wait() == 0, svc.stderr[-3000:]
    return json.loads((tmp_path / name / "summary.json").read_text())


@linux_only
def test_a_lockstep_flight_flies_the_same_bits_on_one_cpu_two_or_any(tmp_path):
    """shared (one CPU, taking turns), split (two CPUs, each end spinning: issue 19) and any (the scheduler's)."""
    shared, free = _flight(tmp_path, "shared", "shared"), _flight(tmp_path, "any", "any")
    split = _flight(tmp_path, "split", "split")
    if len(os.sched_getaffinity(0)) >= 2:
        assert shared["lockstep_cpu"] is not None and split["lockstep_cpu"] is not None
    assert free["lockstep_cpu"] is None
    assert shared["ran_to_end"] and free["ran_to_end"] and split["ran_to_end"]
    for other in ("any", "split"):
        assert (tmp_path / "shared" / "controller.csv").read_bytes() == \
            (tmp_path / other / "controller.csv").read_bytes(), other
    assert shared["setpoints_sent"] == free["setpoints_sent"] == split["setpoints_sent"]


def test_the_spin_is_a_bounded_option():
    from offboard.config import load_config
    from simbridge.testing import ROOT

    paper = ROOT / "configs" / "paper.toml"
    cfg = load_config(paper)
    assert cfg.service.lockstep_spin_us == 1000.0 and cfg.service.lockstep_cpu == "shared"
    assert load_config(paper, ["service.lockstep_cpu=split"]).service.lockstep_cpu == "split"
    for bad in ("-1", "nan", "1e6"):
        with pytest.raises(Exception, match="lockstep_spin_us"):
            load_config(paper, [f"service.lockstep_spin_us={bad}"])
