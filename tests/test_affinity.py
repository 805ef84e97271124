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


def _flight(tmp_path, name: str, cpu: str) -> dict:
    args = ["--sim", "--lockstep", "--udp", free_port(), "--output", "torque", "--duration", 4, "--out",
            tmp_path / name, "--no-zenoh", "--set", f"service.lockstep_cpu={cpu}"]
    with Proc("offboard", args, tmp_path, name, timeout_s=300) as svc:
        assert svc.wait() == 0, svc.stderr[-3000:]
    return json.loads((tmp_path / name / "summary.json").read_text())


@linux_only
def test_a_lockstep_flight_flies_the_same_bits_on_one_cpu_or_any(tmp_path):
    shared, free = _flight(tmp_path, "shared", "shared"), _flight(tmp_path, "any", "any")
    if len(os.sched_getaffinity(0)) >= 2:
        assert shared["lockstep_cpu"] is not None
    assert free["lockstep_cpu"] is None
    assert shared["ran_to_end"] and free["ran_to_end"]
    assert (tmp_path / "shared" / "controller.csv").read_bytes() == (tmp_path / "any" / "controller.csv").read_bytes()
    assert shared["setpoints_sent"] == free["setpoints_sent"]
