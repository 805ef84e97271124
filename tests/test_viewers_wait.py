"""``watch`` and ``foxglove`` started before the service (the README's ``... &`` then ``foxglove``): they wait for
Zenoh, bounded by ``--wait``, with a progress line, and connect once something answers; with nothing there at all
they give up after ``--wait`` seconds, saying how long they waited."""

from __future__ import annotations

import socket
import time

import pytest

from service_procs import Proc, ZenohCollector, free_port, wait_for

VIEWERS = {
    "watch": lambda tcp: ["watch", "--connect", f"tcp/127.0.0.1:{tcp}", "--once"],
    "foxglove": lambda tcp: ["foxglove", "--port", 0, "--connect", f"tcp/127.0.0.1:{tcp}", "--quiet"],
}


@pytest.mark.parametrize("viewer", sorted(VIEWERS))
def test_a_viewer_started_first_waits_for_zenoh_and_connects(tmp_path, viewer):
    tcp = free_port(socket.SOCK_STREAM)
    args = VIEWERS[viewer](tcp) + ["--wait", 120, "--duration", 2]
    with Proc("offboard", args, tmp_path, viewer, timeout_s=150) as v:
        assert wait_for(lambda: "waiting for Zenoh at" in v.stderr, 60), v.stderr
        assert v.proc.poll() is None, f"it waits instead of exiting: {v.stderr}"
        router = ZenohCollector(tcp)  # "the service" comes up
        try:
            code = v.wait()
        finally:
            router.close()
    assert code == 0, v.stderr
    assert "cannot reach" not in v.stderr
    if viewer == "watch":
        assert v.stdout.startswith("vehicle"), v.stdout  # the dashboard's table
    else:
        assert "foxglove bridge: ws://" in v.stdout


@pytest.mark.parametrize("viewer", sorted(VIEWERS))
def test_with_nothing_there_a_viewer_gives_up_after_its_wait(tmp_path, viewer):
    tcp = free_port(socket.SOCK_STREAM)
    t0 = time.monotonic()
    with Proc("offboard", VIEWERS[viewer](tcp) + ["--wait", 2], tmp_path, viewer, timeout_s=120) as v:
        code = v.wait()
    assert code == 2
    assert time.monotonic() - t0 >= 2.0, "it waited"
    assert "waiting for Zenoh at" in v.stderr and "nothing answered in" in v.stderr, v.stderr
