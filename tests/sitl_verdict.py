"""A real-SITL flight's verdict on a busy machine: the controller's, or none when the service's loop was starved;
never a starved loop's failure passed off as the controller's, never a starved flight passed without a word.

The service flies one controller step per fresh state, on the vehicle's clock, in real time: at ``--speedup N`` it
must keep up with N times the vehicle's stream. Starved of CPU it steps on few of them (it acts on the newest and
skips the rest). What it flew on is in its own record: ``summary.json``'s ``loop_rate_hz`` (steps per wall second)
over ``realtime_factor`` (vehicle seconds per wall second) is its steps per second of the vehicle's time, and
``controller.csv``'s ``t_s`` gives its longest pause. Measured on this machine (2 CPUs shared by six engineers):

* starved, ArduCopter x5 at load 20-28: 2-24 steps a second of the vehicle's time, pauses of 0.4-2.7 s; ssnn-appc
  was lost, px4-pos 1.5 m off by the truth while its own estimate said 0.18 m;
* healthy: x1 at the same load, 129-148 steps a second and pauses up to 0.2 s (both tracked, 0.08 / 0.13 m);
  x5 at load 4-6, ~60 a second (ssnn-appc 0.115 m).

So a flight is starved (:data:`STARVED_BELOW_HZ`, :data:`STARVED_PAUSE_S`: ours, between those two sets of figures)
when its loop stepped on fewer than 40 states a second of the vehicle's time, or paused more than 0.5 s of it.
What a test does with a flight (:func:`fly_trusted`), and why a user can trust the result:

* healthy loop: the test's checks decide. A controller loss at a healthy rate fails, as it must;
* starved, the checks passed: it passes (the truth says the vehicle tracked, which a starved loop only makes
  harder), with a warning that names the rate, in pytest's summary;
* starved, the checks failed: no verdict yet. Flown once more in real time (x1: the module's SITL restarted at x1,
  where this machine's loop measured 129-148 Hz at load 20-28, and kept at x1 for the module's remaining flights:
  a machine that starved x5 once will likely do it again, and each retry costs a restart). Healthy there, its
  checks decide; starved again, the test is skipped with both measured rates as the reason: the machine, not the
  controller, decided that flight, and a skip says so where a failure would blame the controller.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import pytest

import sitl

STARVED_BELOW_HZ = 40.0  # ours: steps per second of the vehicle's time (starved 2-24, healthy 60-148 measured)
STARVED_PAUSE_S = 0.5  # ours: the longest pause between steps, vehicle time (starved 0.4-2.7 s, healthy <= 0.2 s)
RETRY_SPEEDUP = 1.0  # real time: the Done-when's own condition, and where the loaded machine kept up


class StarvedLoopWarning(UserWarning):
    """A flight passed although the service's loop was starved (the rate is in the message)."""


@dataclass(frozen=True)
class Health:
    """How the flight's loop kept up: steps per second of the vehicle's time, its longest pause (vehicle s)."""

    steps_hz: float | None
    longest_pause_s: float | None

    @property
    def starved(self) -> bool:
        return ((self.steps_hz is not None and self.steps_hz < STARVED_BELOW_HZ)
                or (self.longest_pause_s is not None and self.longest_pause_s > STARVED_PAUSE_S))

    def text(self) -> str:
        if self.steps_hz is None:
            return "loop rate unknown (no run record)"
        pause = "-" if self.longest_pause_s is None else f"{self.longest_pause_s:.2f} s"
        return (f"{'starved' if self.starved else 'healthy'} loop: {self.steps_hz:.0f} steps a second of the "
                f"vehicle's time, longest pause {pause}")


def loop_health(run: Path) -> Health:
    """The loop's health from the run folder: the service's own ``loop_rate_hz / realtime_factor`` where its
    summary has them (the yardstick's has not: then its controller.csv rows, one per state it acted on, over their
    span); the longest gap between controller.csv rows (rows are at most every 10 ms: a pause shows). Unknown
    (None) where the run left no record, which :attr:`Health.starved` takes as not starved: such a flight fails."""
    import numpy as np

    try:
        summary = json.loads((run / "summary.json").read_text())
        t = np.atleast_1d(np.genfromtxt(run / "controller.csv", delimiter=",", names=True)["t_s"])
    except (OSError, ValueError, KeyError):
        return Health(None, None)
    pause = float(np.diff(t).max()) if t.size > 1 else None
    loop, factor = summary.get("loop_rate_hz"), summary.get("realtime_factor")
    if loop is not None and factor:
        return Health(float(loop) / float(factor), pause)
    span = float(t[-1] - t[0]) if t.size > 1 else 0.0
    return Health(t.size / span if span > 0 else None, pause)


class Vehicle:
    """A test module's one SITL: at the module's speed-up, or in real time once a flight starved (:meth:`slow_down`).
    ``make(speedup)`` gives a Sitl not yet started; :meth:`current` starts it (waited for until the estimator is
    ready), :meth:`stop` ends it by its PID."""

    def __init__(self, make: Callable[[float], sitl.Sitl], speedup: float, ready_timeout_s: float, label: str):
        self.make, self.speedup, self.ready_timeout_s, self.label = make, speedup, ready_timeout_s, label
        self.sitl: sitl.Sitl | None = None

    def current(self) -> sitl.Sitl:
        if self.sitl is None:
            v = self.make(self.speedup)
            try:
                ready = sitl.start_ready(v, self.ready_timeout_s)
            except BaseException:
                v.stop()
                raise
            print(f"\n{self.label} x{v.speedup:g} (instance {v.instance}): HEARTBEAT after {ready.heartbeat_s:.1f} s, "
                  f"estimator ready after {ready.ready_s:.1f} s wall ({ready.ready_boot_s:.1f} s of its time), flags "
                  f"0x{ready.flags:x}")
            self.sitl = v
        return self.sitl

    def slow_down(self) -> bool:
        """Restart the SITL in real time; False if it already is (there is no slower speed-up to try)."""
        if self.speedup <= RETRY_SPEEDUP:
            return False
        print(f"\n{self.label}: the service's loop starved at x{self.speedup:g}; restarting it at x{RETRY_SPEEDUP:g} "
              "for this flight and the module's others")
        self.stop()
        self.speedup = RETRY_SPEEDUP
        return True

    def stop(self) -> None:
        if self.sitl is not None:
            self.sitl.stop()
            self.sitl = None


def fly_trusted(vehicle: Vehicle, fly: Callable[[sitl.Sitl, Path], dict], check: Callable[[dict], None],
                out: Path) -> dict:
    """Fly ``fly(sitl, folder)`` (a dict whose ``"run"`` is the run folder it left, summary.json and controller.csv)
    and judge it with ``check(flight)`` (AssertionError on a failure), as the module docstring says: a failure at a
    healthy loop rate is raised; a starved one is flown once more in real time, then skipped if starved again; a
    starved pass warns. The flight that was judged."""
    tries = []
    for attempt in range(2):
        v = vehicle.current()
        flight = fly(v, out / f"try{attempt}")
        health = loop_health(flight["run"])
        print(f"  x{v.speedup:g}: {health.text()}")
        try:
            check(flight)
        except AssertionError as exc:
            if not health.starved:
                raise
            tries.append(f"x{v.speedup:g}: {health.text()} (failed: {(str(exc) or type(exc).__name__).splitlines()[0][:200]})")
            if not vehicle.slow_down():
                break
            continue
        if health.starved:
            warnings.warn(StarvedLoopWarning(f"passed at x{v.speedup:g} with a {health.text()}"), stacklevel=2)
        return flight
    pytest.skip("no verdict: the service's loop was starved of CPU, not the controller judged; " + "; ".join(tries))


def fly_service(v: sitl.Sitl, run: Path, config, flight: tuple[str, str, str], timeout_s: float) -> dict:
    """One service flight from the ground on the SITL ``v``: ``flight`` = (mission, output, controller), the
    README's command with ``--config config``; then the vehicle is put back on the ground (the next flight starts
    there). What the checks need: the exit code, the service's messages, its run folder, a name."""
    import time

    import sitl_yardstick
    from service_procs import Proc

    mission, output, controller = flight
    run.mkdir(parents=True, exist_ok=True)
    args = ["--udp", v.port, "--config", config, "--controller", controller, "--output", output, "--mission", mission,
            "--no-zenoh", "--out", run / "out"]
    t0 = time.monotonic()
    try:
        with Proc("offboard", args, run, "service", timeout_s=timeout_s) as p:
            rc = p.wait()
    finally:
        assert v.alive(), f"the SITL died: {v.log_tail()}"
        landed_by_us = sitl_yardstick.settle_on_ground(v.kind, v.port)
    name = f"{controller} {output} {mission} x{v.speedup:g}"
    print(f"\n{name}: {time.monotonic() - t0:.1f} s wall" + (" (landed after a hand-over)" if landed_by_us else ""))
    return {"rc": rc, "err": p.stderr, "run": run / "out", "name": name}


def running(v: Vehicle):
    """A module fixture's body: ``yield from running(Vehicle(...))`` gives its tests the vehicle, ended after them."""
    try:
        yield v
    finally:
        v.stop()


def service_flight(config, flight: tuple[str, str, str], timeout_s: float) -> Callable[[sitl.Sitl, Path], dict]:
    """:func:`fly_service` of ``flight`` = (mission, output, controller), as :func:`fly_trusted` takes it."""
    return lambda v, run: fly_service(v, run, config, flight, timeout_s)


def judged_mission(f: dict, plumbing: tuple[str, ...]) -> tuple[dict, dict]:
    """A service flight's first checks (exit 0, every ``plumbing`` line in the service's messages), then its judge by
    the truth: (judged, the service's summary)."""
    err = f["err"]
    assert f["rc"] == 0, err[-3000:]
    for said in plumbing:
        assert said in err, f"{said!r} not in the service's messages:\n{err[-3000:]}"
    judged = sitl.judge_by_truth(f["run"])
    return judged, judged["summary"]
