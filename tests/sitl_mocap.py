"""A motion-capture system for PX4 SIH: the simulator's truth, with a camera system's noise, fed to EKF2 as
external vision (issue 22; docs/results/sitl.md, "PX4 SIH with motion capture").

Why: SIH's simulated GPS reports eph 0.9 m and 0.4 m/s for a noise of 0.14-0.2 m and 0.06-0.16 m/s, so EKF2
weights it as several times noisier than it is and wanders 0.25-0.4 m RMS off the truth in figure8, whatever
flies (docs/results/sitl.md, "Is the truth right?"); no EKF2 parameter fixes it. Offboard controllers are flown
indoors on a motion-capture system far more than on GPS (PX4 docs, "Using Vision or Motion Capture Systems for
Position Estimation"), and that setup is what this module gives SIH: EKF2 then fuses a pose as good as a
camera system's, and a flight can be judged by the truth to centimetres.

What a real mocap bridge (vrpn / mavros, or a MAVLink router) does, here on its own link:

* It reads SIH's ground truth, HIL_STATE_QUATERNION, on SIH's display link (PX4 sends it from UDP 19450+i to
  127.0.0.1:19410+i at 25 Hz, px4-rc.mavlink). Once it arrives the relay raises it to :data:`RATE_HZ` with PX4's
  own shell command, ``px4-mavlink --instance i stream -r RATE -s HIL_STATE_QUATERNION -u 19450+i`` (that link
  answers no MAVLink command: SET_MESSAGE_INTERVAL there is not acknowledged and changes nothing).
* It sends ODOMETRY (frame MAV_FRAME_LOCAL_NED, child MAV_FRAME_BODY_FRD: pose only, velocities NaN; estimator
  type VISION, since PX4 routes MOCAP to vehicle_mocap_odometry, which EKF2 does not read) back on the same
  link, position and attitude each with white noise of :data:`NOISE_M` / :data:`NOISE_RAD` (standard deviation per
  axis; OURS: a few times a Vicon or OptiTrack system's sub-millimetre jitter, so the figure is not
  flattered), and that covariance. The local frame is north-east-down about the first truth sample, projected as
  EKF2 projects GPS (sitl_truth.px4_project); up to the timestamp (the arrival time: no TIMESYNC is answered, so
  PX4 stamps the sample on receipt, PX4 Timesync::sync_stamp) it is the same truth the judge reads.
* :data:`PARAMS` are what PX4's mocap page asks of EKF2: vision position, height and yaw fused
  (EKF2_EV_CTRL 11), vision as the height reference (EKF2_HGT_REF 3), GPS and the barometer not fused
  (EKF2_GPS_CTRL 0, EKF2_BARO_CTRL 0), nor SIH's distance sensor (EKF2_RNG_CTRL 0: beside vision it moved
  the height 0.05 m on the ground and 0.2 m in flight, measured), nor the magnetometer (EKF2_MAG_TYPE 5, none: the
  heading is the pose's; beside it the magnetometer held arming back, "heading estimate not stable"); the vision
  noise floors at 0.01 m and 0.01 rad (EKF2_EVP_NOISE, EKF2_EVA_NOISE; ours: EKF2 fuses the larger of floor and
  message, so twice the noise sent), and no vision delay (EKF2_EV_DELAY 0: the pose is stamped on arrival).
  They are given at boot as PX4_PARAM_* (PX4's rcS sets them), so EKF2 starts on them.

The relay runs in a thread of the test process, bounded in time, and closes its socket when stopped.
"""

from __future__ import annotations

import math
import socket
import subprocess
import threading
import time
from pathlib import Path

import numpy as np

from sitl_truth import px4_project

RATE_HZ = 50.0  # the pose's rate (PX4's page: 30-50 Hz for EKF2)
NOISE_M = 0.005  # position noise, standard deviation per axis (m); ours: above a camera system's, see above
NOISE_RAD = 0.005  # attitude noise, per axis (rad)
PARAMS = {"EKF2_EV_CTRL": 11, "EKF2_HGT_REF": 3, "EKF2_GPS_CTRL": 0, "EKF2_BARO_CTRL": 0, "EKF2_RNG_CTRL": 0,
          "EKF2_MAG_TYPE": 5,
          "EKF2_EVP_NOISE": 0.01, "EKF2_EVA_NOISE": 0.01, "EKF2_EV_DELAY": 0.0}
MAX_RUN_S = 4 * 3600.0  # the relay stops itself after this long (a bound on its loop; a 10-flight table is ~15 min)


def boot_env(env: dict) -> dict:
    """``env`` with :data:`PARAMS` as PX4_PARAM_* (set by PX4's rcS at boot)."""
    return {**env, **{f"PX4_PARAM_{k}": f"{v:g}" for k, v in PARAMS.items()}}


def ports(instance: int) -> tuple[int, int]:
    """(where PX4's SIH display link sends, where it listens) for PX4 instance ``instance``."""
    return 19410 + instance, 19450 + instance


class MocapRelay:
    """The truth, noised, back to EKF2 as ODOMETRY (module docstring). ``start()``, then ``stop()``; ``sent``
    counts the poses sent, ``truth_seen`` the truth samples read."""

    def __init__(self, instance: int, workdir, seed: int = 0, noise_m: float = NOISE_M, noise_rad: float = NOISE_RAD,
                 rate_hz: float = RATE_HZ, ports_: tuple[int, int] | None = None):
        from offboard.mavlink.protocol import M  # (MAVLink 2 before pymavlink's dialect)
        from pymavlink.dialects.v20 import common

        self.M = M
        self.instance, self.workdir = instance, workdir
        self.listen, self.px4 = ports_ or ports(instance)  # (``ports_``: others than the instance's, for tests)
        self.noise_m, self.noise_rad, self.rate_hz = noise_m, noise_rad, rate_hz
        self.rng = np.random.default_rng(seed)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", self.listen))
        self.sock.settimeout(0.1)
        # a system of its own (PX4 ignores commands from its own id); MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY
        self.mav = common.MAVLink(None, srcSystem=245, srcComponent=197)
        self._dialect = common
        self.origin = None
        self.last_ned = None  # the last pose's position sent (north, east, down; m)
        self.sent = self.truth_seen = 0
        self.rate_set = None  # the stream command's exit code, once it has run
        self.errors, self.last_error = 0, ""  # truth samples that could not be turned into a pose, and why
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mocap-relay", daemon=True)

    def start(self) -> "MocapRelay":
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=25.0)  # (at most one recv timeout, or the stream command's)
        self.sock.close()

    def _send(self, msg) -> None:
        try:
            self.sock.sendto(msg.pack(self.mav), ("127.0.0.1", self.px4))
        except OSError:
            pass
        self.mav.seq = (self.mav.seq + 1) % 256  # (pack() leaves the sequence where it was; send() would move it)

    def _raise_rate(self) -> None:
        """The truth's stream to :data:`RATE_HZ`, by PX4's shell (module docstring); its exit code is kept."""
        cmd = [str(self.workdir / "bin" / "px4-mavlink"), "--instance", str(self.instance), "stream", "-r",
               f"{self.rate_hz:g}", "-s", "HIL_STATE_QUATERNION", "-u", str(self.px4)]
        try:
            self.rate_set = subprocess.run(cmd, cwd=self.workdir, stdout=subprocess.DEVNULL,
                                           stderr=subprocess.DEVNULL, timeout=20.0).returncode
        except (OSError, subprocess.TimeoutExpired):
            self.rate_set = -1

    def _run(self) -> None:
        end = time.monotonic() + MAX_RUN_S
        while not self._stop.is_set() and time.monotonic() < end:
            if self.truth_seen and self.rate_set is None:
                self._raise_rate()
            try:
                data, _ = self.sock.recvfrom(4096)
            except (socket.timeout, OSError):
                continue
            try:  # each datagram on its own: a junk frame's claimed length must not swallow the next datagram
                parser = self._dialect.MAVLink(None)
                parser.robust_parsing = True
                msgs = parser.parse_buffer(data) or []
            except Exception:  # noqa: BLE001 (a bad datagram is dropped)
                continue
            for msg in msgs:
                if msg.get_type() == "HIL_STATE_QUATERNION":
                    self.truth_seen += 1
                    try:
                        self._send(self.odometry(msg))
                    except Exception as exc:  # noqa: BLE001 (counted and kept, and the next sample tried)
                        self.errors += 1
                        self.last_error = f"{type(exc).__name__}: {exc}"

    def odometry(self, hil):
        """ODOMETRY for one HIL_STATE_QUATERNION: the pose in the north-east-down frame about the first sample,
        with noise (module docstring)."""
        lat, lon, alt = hil.lat * 1e-7, hil.lon * 1e-7, hil.alt * 1e-3
        if self.origin is None:
            self.origin = (lat, lon, alt)
        north, east = px4_project(lat, lon, self.origin[0], self.origin[1])
        pos = np.array([float(north), float(east), -(alt - self.origin[2])]) + self.rng.normal(0.0, self.noise_m, 3)
        q = np.array(hil.attitude_quaternion, dtype=float)
        q = q / max(np.linalg.norm(q), 1e-9)
        if self.noise_rad > 0:  # a small rotation about a random axis, composed on the right (the body)
            d = self.rng.normal(0.0, self.noise_rad, 3) / 2.0
            dq = np.array([1.0, *d]) / math.sqrt(1.0 + float(d @ d))
            w, x, y, z = q
            a, b, c, e = dq
            q = np.array([w * a - x * b - y * c - z * e, w * b + x * a + y * e - z * c,
                          w * c - x * e + y * a + z * b, w * e + x * c - y * b + z * a])
        nan = float("nan")
        pcov = [nan] * 21
        pcov[0] = pcov[6] = pcov[11] = self.noise_m ** 2
        pcov[15] = pcov[18] = pcov[20] = self.noise_rad ** 2
        self.sent += 1
        self.last_ned = pos
        return self.mav.odometry_encode(
            int(time.monotonic() * 1e6), self.M.MAV_FRAME_LOCAL_NED, self.M.MAV_FRAME_BODY_FRD,
            *pos.tolist(), q.tolist(), nan, nan, nan, nan, nan, nan, pcov, [nan] * 21, 0,
            self.M.MAV_ESTIMATOR_TYPE_VISION, 100)


def main(argv=None) -> int:
    """``--boot-env``: the PX4_PARAM_* assignments (for ``env ... run_sih.sh``); else run the relay for PX4
    instance ``--instance`` (its working folder ``--workdir``: PX4_WORKDIR) until Ctrl-C or ``--seconds``."""
    import argparse
    import sys

    ap = argparse.ArgumentParser(description="A motion-capture pose for PX4 SIH: SIH's truth, with noise, to "
                                 "EKF2 as ODOMETRY (tests/sitl_mocap.py's docstring says what and why)")
    ap.add_argument("--boot-env", action="store_true", help="print the EKF2 parameters as PX4_PARAM_*=V and exit")
    ap.add_argument("--instance", type=int, default=0, help="PX4_INSTANCE (default 0)")
    ap.add_argument("--workdir", type=Path, help="PX4_WORKDIR of that instance (for its px4-mavlink command)")
    ap.add_argument("--seconds", type=float, default=MAX_RUN_S, help=f"stop after this long (default {MAX_RUN_S:g})")
    ap.add_argument("--seed", type=int, default=0, help="the noise's seed (default 0)")
    a = ap.parse_args(argv)
    if a.boot_env:
        print(" ".join(f"{k}={v}" for k, v in boot_env({}).items()))
        return 0
    if a.workdir is None:
        ap.error("--workdir (PX4_WORKDIR) is needed to run the relay")
    import signal

    def _stop(signum, frame):  # SIGTERM (kill), and SIGINT even in a background job (where it starts ignored)
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    relay = MocapRelay(a.instance, a.workdir, seed=a.seed).start()
    print(f"mocap: truth from 127.0.0.1:{relay.listen}, poses to 127.0.0.1:{relay.px4} (Ctrl-C to stop)",
          file=sys.stderr)
    end = time.monotonic() + min(a.seconds, MAX_RUN_S)
    try:
        while time.monotonic() < end and relay._thread.is_alive():
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        relay.stop()
    print(f"mocap: {relay.sent} poses sent from {relay.truth_seen} truth samples ({relay.errors} unusable)",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # (offboard, when run as a script)
    sys.exit(main())
