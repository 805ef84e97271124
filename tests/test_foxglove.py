"""Foxglove (issue 12): the bridge serves a live service flight to a WebSocket client in another process (channels
advertised, values equal to the Zenoh telemetry), and every run folder's flight.mcap reads back with the mcap
reader (channels, schemas, message counts and values of the flight)."""

from __future__ import annotations

import json
import math
import os
import socket
import subprocess
import sys

import numpy as np
import pytest

from offboard.foxglove.channels import PATH_SEND_S, PER_SNAPSHOT, SCHEMAS, channel_topics
from service_procs import ROOT, Proc, ZenohCollector, free_port, wait_for, zenoh_client_config

pytest.importorskip("websockets")
mcap_reader = pytest.importorskip("mcap.reader")


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    """A 6 s lockstep service flight (vehicle uav7) with Zenoh to the test's router, the bridge on a free loopback
    port and a WebSocket client process subscribed to everything it advertises."""
    tmp = tmp_path_factory.mktemp("foxglove")
    tcp, ws_port = free_port(socket.SOCK_STREAM), free_port(socket.SOCK_STREAM)
    col = ZenohCollector(tcp)
    zcfg = zenoh_client_config(tmp, tcp)
    ready, stop, out = tmp / "ready", tmp / "stop", tmp / "client.json"
    try:
        bridge_args = ["foxglove", "--port", ws_port, "--zenoh-config", zcfg, "--duration", 120]
        with Proc("offboard", bridge_args, tmp, "bridge", timeout_s=150) as bridge:
            assert wait_for(lambda: "foxglove bridge: ws://127.0.0.1:" in bridge.stdout, 30.0), bridge.stderr
            client_args = ["--url", f"ws://127.0.0.1:{ws_port}", "--out", out, "--ready", ready, "--stop", stop,
                           "--seconds", 120]
            with Proc("tests.foxglove_client", client_args, tmp, "client", timeout_s=150) as client:
                assert wait_for(ready.exists, 30.0), client.stderr
                svc_args = ["--sim", "--lockstep", "--udp", free_port(), "--output", "torque", "--duration", 6,
                            "--out", tmp / "run", "--zenoh-config", zcfg, "--vehicle", "uav7", "--quiet"]
                with Proc("offboard", svc_args, tmp, "service", timeout_s=150) as svc:
                    code = svc.wait()
                summary = json.loads((tmp / "run" / "summary.json").read_text())
                final_t = summary["final_error"]["time_s"]
                got_last = lambda: any(k.endswith("/setpoint") and v["time_s"] == final_t for k, v in col.samples)
                wait_for(got_last, 5.0)
                wait_for(lambda: False, 1.0)  # the bridge forwards the last snapshot too
                stop.write_text("stop\n")
                assert client.wait(30) == 0, client.stderr
            bridge.interrupt()
            assert bridge.wait(30) == 0, bridge.stderr
        yield code, summary, col, json.loads(out.read_text()), tmp / "run", svc
    finally:
        col.close()


def test_the_bridge_advertises_every_channel_with_its_schema(live):
    _, _, _, got, _, _ = live
    assert got["subprotocol"] == "foxglove.sdk.v1"  # the SDK's name of the Foxglove WebSocket protocol
    assert got["server"]["op"] == "serverInfo" and got["server"]["name"] == "ssnn-appc offboard"
    by_topic = {c["topic"]: c for c in got["channels"]}
    for topic, schema in channel_topics("uav7").items():
        ch = by_topic[topic]
        assert ch["schemaName"] == schema
        if schema.startswith("ssnn_appc."):
            assert ch["encoding"] == "json" and ch["schemaEncoding"] == "jsonschema"
            assert json.loads(ch["schema"]) == SCHEMAS[schema]
        else:
            assert ch["encoding"] == "protobuf" and ch["schema"]
        assert got["messages"].get(topic), f"no message on {topic}; others: {got.get('others')}; channels: {[(c['id'], c['topic']) for c in got['channels']]}"


def test_the_bridge_messages_carry_the_zenoh_values(live):
    code, summary, col, got, _, svc = live
    assert code == 0, svc.stderr[-2000:]
    zt = {v["time_s"]: v for k, v in col.samples if k == "ssnn_appc/uav7/telemetry"}
    ze = {v["time_s"]: v for k, v in col.samples if k == "ssnn_appc/uav7/envelope"}
    zs = {v["time_s"]: v for k, v in col.samples if k == "ssnn_appc/uav7/setpoint"}
    tel = [m["value"] for m in got["messages"]["/uav7/telemetry"]]
    assert len(tel) >= 2  # how many is the wall time's (telemetry at 50 Hz of it); each one is checked below
    for m in tel:
        z = zt[m["time_s"]]
        assert [m["position_m"][a] for a in "xyz"] == z["position_m"]
        assert [m["reference_m"][a] for a in "xyz"] == z["reference_m"]
        assert [m["attitude_error_rad"][a] for a in ("phi", "theta", "psi")] == z["attitude_error_rad"]
    positions = {tuple(v["position_m"]): v for v in zt.values()}
    for m in got["messages"]["/uav7/tf"]:
        tf = m["value"]
        assert tf["parent"] == "world" and tf["child"] == "uav7"
        z = positions[tuple(tf["translation"])]
        assert tf["rotation"] == pytest.approx(_zyx_quaternion(*z["euler_rad"]), abs=1e-12)
    for m in got["messages"]["/uav7/envelope"]:
        v, z = m["value"], ze[m["value"]["time_s"]]
        for a, za in z["axes"].items():
            assert (v[a]["e"], v[a]["upper"], v[a]["lower"]) == (za["e"], za["rho"], -za["rho"])
        assert v["violations"] == sum(za["violations"] for za in z["axes"].values())
    for m in got["messages"]["/uav7/setpoint"]:
        v, z = m["value"], zs[m["value"]["time_s"]]
        assert (v["thrust"], v["thrust_N"], list(v["torque_N_m"].values())) == (z["thrust"], z["thrust_N"],
                                                                                 z["torque_N_m"])
    for m in got["messages"]["/uav7/saturation"]:
        z = zs[m["value"]["time_s"]]
        assert [m["value"][c] for c in ("thrust", "phi", "theta", "psi")] == [int(b) for b in z["saturated"].values()]
    assert tel[-1]["time_s"] == summary["final_error"]["time_s"], "the bridge got the flight's last snapshot"
    last_net = got["messages"]["/uav7/ssnn/position"][-1]["value"]
    assert last_net["neurons"] == summary["neurons"]["position"]["final"]


def _qmul(a, b):
    (ax, ay, az, aw), (bx, by, bz, bw) = a, b
    return (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)


def _zyx_quaternion(phi, theta, psi):
    """q = q_z(psi) q_y(theta) q_x(phi), (x, y, z, w): body FLU -> world ENU for ZYX Euler angles."""
    qx = (math.sin(phi / 2), 0.0, 0.0, math.cos(phi / 2))
    qy = (0.0, math.sin(theta / 2), 0.0, math.cos(theta / 2))
    qz = (0.0, 0.0, math.sin(psi / 2), math.cos(psi / 2))
    return _qmul(_qmul(qz, qy), qx)


def _read_mcap(path):
    with open(path, "rb") as f:
        reader = mcap_reader.make_reader(f)
        summ = reader.get_summary()
        topics = {c.topic: (summ.schemas[c.schema_id].name, summ.schemas[c.schema_id].encoding,
                            summ.statistics.channel_message_counts.get(c.id, 0)) for c in summ.channels.values()}
        last = {}
        for schema, channel, message in reader.iter_messages():
            if channel.message_encoding == "json":
                last[channel.topic] = json.loads(message.data)
    return topics, last


def _csv(path):
    return np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2), path.read_text().split("\n", 1)[0].split(",")


def _check_recording(run_dir, vehicle: str):
    summary = json.loads((run_dir / "summary.json").read_text())
    topics, last = _read_mcap(run_dir / "flight.mcap")
    log, cols = _csv(run_dir / "controller.csv")
    assert set(topics) == set(channel_topics(vehicle))
    for topic, schema in channel_topics(vehicle).items():
        name, encoding, count = topics[topic]
        assert name == schema and encoding == ("jsonschema" if schema.startswith("ssnn_appc.") else "protobuf")
        assert count == summary["mcap"]["channels"][topic], topic
        short = topic.split("/", 2)[2]
        if short in PER_SNAPSHOT:
            assert count == len(log), topic  # one message per controller.csv row
    t = log[:, cols.index("t_s")]
    assert topics[f"/{vehicle}/path"][2] == pytest.approx((t[-1] - t[0]) / PATH_SEND_S, abs=2)
    tel = last[f"/{vehicle}/telemetry"]
    assert tel["time_s"] == pytest.approx(t[-1])
    assert [tel["position_m"][a] for a in "xyz"] == pytest.approx(
        [log[-1, cols.index(f"pos_{a}")] for a in "xyz"], rel=1e-8)
    # the recording is controller.csv's (every 10th step): its last row, which may precede the summary's last step
    assert last[f"/{vehicle}/ssnn/position"]["neurons"] == log[-1, cols.index("neurons_pos")]
    return summary


def test_the_service_flight_has_its_flight_mcap(live):
    _, _, _, _, run, _ = live
    s = _check_recording(run, "uav7")
    assert s["mcap"]["file"] == "flight.mcap" and s["mcap"]["messages"] > 0


def test_a_simulate_run_folder_has_its_flight_mcap(tmp_path):
    """``python -m offboard simulate`` (the command line hands the run folder Foxglove's writer)."""
    p = subprocess.run([sys.executable, "-m", "offboard", "simulate", "--duration", "2", "--quiet",
                        "--out", str(tmp_path / "run")], cwd=ROOT, capture_output=True, text=True, timeout=300,
                       env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert p.returncode == 0, p.stderr[-3000:]
    s = _check_recording(tmp_path / "run", "vehicle1")
    assert s["mcap"]["file"] == "flight.mcap" and s["mcap"]["channels"]["/vehicle1/tf"] == 200


def test_a_plain_service_flight_has_its_flight_mcap(tmp_path):
    """``python -m offboard --sim`` without Zenoh (nothing of the bridge running): the service's run folder."""
    args = ["--sim", "--lockstep", "--udp", free_port(), "--output", "torque", "--duration", 1, "--no-zenoh",
            "--no-tlog", "--quiet", "--out", tmp_path / "run"]
    with Proc("offboard", args, tmp_path, "service", timeout_s=300) as svc:
        code = svc.wait()
    assert code == 0, svc.stderr[-3000:]
    vehicle = json.loads((tmp_path / "run" / "summary.json").read_text())["vehicle"]
    s = _check_recording(tmp_path / "run", vehicle)
    assert s["mcap"]["file"] == "flight.mcap" and s["mcap"]["messages"] > 0


def test_the_run_folder_writes_the_recording_it_is_handed(tmp_path, cfg):
    """write_run records through the writer it is given: none, no flight.mcap (``mcap`` null); one that fails, the
    rest of the folder all the same with its error in ``mcap``."""
    from offboard.foxglove.record import record_run_folder
    from offboard.runlog import write_run
    from offboard.sim import run_simulation

    res = run_simulation(cfg, "ssnn-appc", duration_s=0.5, progress=False)
    assert write_run(res, tmp_path / "none")["mcap"] is None
    assert not (tmp_path / "none" / "flight.mcap").exists() and (tmp_path / "none" / "controller.csv").exists()

    def broken(res, out):
        raise OSError("disk full")

    s = write_run(res, tmp_path / "broken", broken)
    assert s["mcap"] == {"file": None, "error": "OSError: disk full"}
    assert json.loads((tmp_path / "broken" / "summary.json").read_text())["mcap"] == s["mcap"]
    s = write_run(res, tmp_path / "given", record_run_folder)
    assert s["mcap"]["channels"]["/vehicle1/tf"] == 50 and (tmp_path / "given" / "flight.mcap").exists()


def test_the_layout_file_is_the_generated_one_and_names_our_channels():
    from offboard.foxglove.layout import layout_json

    text = (ROOT / "docs" / "foxglove-layout.json").read_text()
    assert text == layout_json("vehicle1"), "regenerate: python -m offboard foxglove --write-layout " \
                                            "docs/foxglove-layout.json"
    layout = json.loads(text)
    topics = set(channel_topics("vehicle1"))
    used = {v.split(".")[0] for v in _strings(layout) if v.startswith("/vehicle1/")}
    assert used and used <= topics, used - topics
    assert any(p.get("panelType") == "ThreeDee" for p in _panels(layout))
    assert sum(p.get("panelType") == "Plot" for p in _panels(layout)) >= 5


def _strings(node):
    if isinstance(node, dict):
        for k, v in node.items():
            yield k
            yield from _strings(v)
    elif isinstance(node, list):
        for v in node:
            yield from _strings(v)
    elif isinstance(node, str):
        yield node


def _panels(node):
    if isinstance(node, dict):
        if node.get("type") == "panel":
            yield node
        for v in node.values():
            yield from _panels(v)
    elif isinstance(node, list):
        for v in node:
            yield from _panels(v)
