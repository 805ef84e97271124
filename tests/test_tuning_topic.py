"""Issue 20: [tuning] auto's result on Zenoh (the ``tuning`` topic), as summary.json reports it."""

from __future__ import annotations

import json
import math
import socket

import numpy as np
import pytest

from conftest import ROOT
from offboard.config_guards import TuningConfig
from offboard.service.schema import TuningTopic
from offboard.setpoints import AutoLead
from service_procs import Proc, ZenohCollector, free_port, wait_for, zenoh_client_config


def test_the_topic_is_the_tuners_report():
    """A roll and pitch that follow what is sent 0.25 s late: after the first fit the topic carries the report's lead
    and lag; before it, and without a tuner, the neutral values."""
    tuner = AutoLead(TuningConfig(auto=True, first_fit_s=4.0, refit_s=2.0), lead_s=0.1)
    assert TuningTopic.of(0.0, None) == TuningTopic.none(0.0) and TuningTopic.none().auto is False
    lag, dt = 0.25, 0.005
    sent = lambda t: (0.2 * math.sin(1.3 * t), 0.15 * math.sin(0.9 * t + 1.0))  # noqa: E731
    before = None
    for k in range(int(8.0 / dt)):
        t = k * dt
        phi, theta = sent(t)
        measured = sent(max(0.0, t - lag)) + (0.0,)
        tuner.observe(t, phi, theta, np.array(measured))
        if t < 3.9:
            before = TuningTopic.of(t, tuner)
    assert before.auto and before.fits_tried == 0 and before.lag_s == -1.0 and before.lead_s == 0.1
    topic, report = TuningTopic.of(8.0, tuner), tuner.report()
    assert topic.auto and topic.fits_tried == report["fits_tried"] >= 2 and topic.fits_used == report["fits_used"] >= 2
    assert topic.lead_s == pytest.approx(report["lead_s"]) and topic.file_lead_s == 0.1
    assert topic.lag_s == pytest.approx(lag, abs=0.02), "the equivalent lag of the last fit"
    assert topic.r2 == pytest.approx(report["last_fit"]["r2"]) and topic.r2 > 0.9
    assert topic.floors_m == [] and topic.floor_scale == 1.0  # floors_reference_lag_s 0: the file's floors stand


def test_a_tuning_flight_publishes_its_fits(tmp_path):
    """x500_px4_attitude.toml ([tuning] auto on) through simbridge's stock PX4 loop, lockstep, 12 s: the last
    ``tuning`` sample says what summary.json says; a torque flight says auto is off (tests/test_service.py's)."""
    tcp = free_port(socket.SOCK_STREAM)
    col = ZenohCollector(tcp)
    try:
        args = ["--sim", "--lockstep", "--udp", free_port(), "--output", "attitude", "--mission", "figure8",
                "--config", ROOT / "configs" / "airframes" / "x500_px4_attitude.toml", "--duration", 12,
                "--out", tmp_path / "run", "--zenoh-config", zenoh_client_config(tmp_path, tcp), "--vehicle", "uav9",
                "--quiet"]
        with Proc("offboard", args, tmp_path, "service", timeout_s=300) as svc:
            code = svc.wait()
        assert code == 0, svc.stderr[-3000:]
        s = json.loads((tmp_path / "run" / "summary.json").read_text())
        want = s["tuning"]
        assert want["auto"] and want["fits_used"] >= 1, want
        wait_for(lambda: (col.last("tuning")[1] or {}).get("fits_tried") == want["fits_tried"], 5.0)
        _, got = col.last("tuning")
        assert got["auto"] is True and got["fits_used"] == want["fits_used"]
        assert got["lead_s"] == pytest.approx(want["lead_s"]) and got["file_lead_s"] == pytest.approx(0.25)
        last = want["last_fit"]
        assert got["lag_s"] == pytest.approx(last["time_constant_s"] + last["delay_s"]) and 0.1 < got["lag_s"] < 0.6
        assert got["r2"] == pytest.approx(last["r2"])
        keys = [k for k, _ in col.samples]
        assert keys.count("ssnn_appc/uav9/tuning") >= 2, "published through the flight"
    finally:
        col.close()
