"""``flight.mcap`` of a run folder: the live bridge's channels (:mod:`.channels`), written by the Foxglove SDK.

Every row of ``controller.csv`` (the recorder's 100 Hz log, offline or flown) is first turned into the Zenoh
topics a live flight publishes (:func:`topics_of_row`: the same fields, from the log's columns), then goes through
the same :class:`~.channels.VehicleChannels` as the bridge, so a recording and a live view carry the same channels,
schemas and values. Message times are the flight clock (``t_s``) from the epoch: a recording starts at
1970-01-01 00:00:00 UTC + its first step. What the log does not hold is filled in plainly: the telemetry ``mode``
is ``OFFLINE`` for ``simulate`` and ``OFFBOARD`` for a service flight, ``armed`` is true, and the envelope's
violations are the run's total so far (the log keeps no per-axis count).
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np

from ..control.types import ATTITUDE_AXES, AXES, AXIS_CHANNEL, CHANNEL_NAMES, CHANNELS, POSITION_AXES
from ..recorder import LOG_COLUMNS
from .channels import VehicleChannels

__all__ = ["write_mcap", "mcap_bytes", "mcap_of_result", "record_run_folder", "topics_of_row", "csv_rows",
           "MCAP_NAME"]

MCAP_NAME = "flight.mcap"
_DELTA_U_COL = {"thrust": "delta_u_f", "phi": "delta_u_phi", "theta": "delta_u_theta", "psi": "delta_u_psi"}
_SAT_COL = {"thrust": "sat_f", "phi": "sat_phi", "theta": "sat_theta", "psi": "sat_psi"}


class _Row:
    """Columns of one log row by name."""

    def __init__(self, columns):
        self.ix = {c: i for i, c in enumerate(columns)}

    def vec(self, row, names):
        return [float(row[self.ix[n]]) for n in names]


def topics_of_row(cols: _Row, row, thrust_max_N: float, mode: str, output: str) -> list[tuple[str, dict]]:
    """The Zenoh topics (docs/telemetry.md shapes) of one log row, in the order the service publishes them."""
    t = float(row[cols.ix["t_s"]])
    v = cols.vec
    tel = {"time_s": t, "mode": mode, "armed": True, "position_m": v(row, [f"pos_{a}" for a in POSITION_AXES]),
           "velocity_m_s": v(row, [f"vel_{a}" for a in POSITION_AXES]),
           "euler_rad": v(row, [f"euler_{a}" for a in ATTITUDE_AXES]),
           "euler_rate_rad_s": v(row, [f"euler_rate_{a}" for a in ATTITUDE_AXES]),
           "reference_m": v(row, [f"ref_pos_{a}" for a in POSITION_AXES]),
           "position_error_m": v(row, [f"e_pos_{a}" for a in POSITION_AXES]),
           "attitude_error_rad": v(row, [f"e_att_{a}" for a in ATTITUDE_AXES])}
    errors = tel["position_error_m"] + tel["attitude_error_rad"]
    total = int(row[cols.ix["violations_total"]])
    axes = {}
    for i, a in enumerate(AXES):
        rho = float(row[cols.ix[f"rho_{a}"]])
        axes[a] = {"e": errors[i], "rho": rho, "lower": -rho, "upper": rho, "eps": float(row[cols.ix[f"eps_{a}"]]),
                   "delta_u": float(row[cols.ix[f"delta_u_{CHANNELS[AXIS_CHANNEL[i]]}"]]),
                   "violations": total if i == 0 else 0}
    nets = []
    for which, tag in (("position", "pos"), ("attitude", "att")):
        sl = POSITION_AXES if which == "position" else ATTITUDE_AXES
        nets.append((f"ssnn/{which}", {
            "neurons": int(row[cols.ix[f"neurons_{tag}"]]), "splits": int(row[cols.ix[f"splits_{tag}"]]),
            "prunes": int(row[cols.ix[f"prunes_{tag}"]]), "weight_norm": float(row[cols.ix[f"wnorm_{tag}"]]),
            "d_hat": v(row, [f"d_hat_{a}" for a in sl]), "mu_hat": v(row, [f"mu_hat_{a}" for a in sl])}))
    thrust_N = float(row[cols.ix["thrust_N"]])
    sp = {"time_s": t, "mode": output, "thrust": min(1.0, max(0.0, thrust_N / thrust_max_N)), "thrust_N": thrust_N,
          "torque_N_m": v(row, [f"torque_{a}" for a in ATTITUDE_AXES]),
          "saturated": {c: bool(row[cols.ix[_SAT_COL[c]]]) for c in CHANNEL_NAMES}}
    return [("telemetry", tel), ("envelope", {"time_s": t, "axes": axes}), *nets, ("setpoint", sp)]


def csv_rows(path: str | Path):
    """(columns, rows) of a controller.csv, the rows read one at a time (a long flight's log is never held whole)."""
    f = open(path)
    columns = f.readline().strip().split(",")

    def rows():
        with f:
            for line in f:
                if line.strip():
                    yield [float(x) for x in line.split(",")]

    return columns, rows()


def _record(sink, log, columns, vehicle: str, thrust_max_N: float, mode: str, output: str) -> dict:
    """``log``: an array of rows, or an iterable of row lists."""
    import foxglove

    ctx = foxglove.Context()
    writer = foxglove.open_mcap(sink, allow_overwrite=True, context=ctx)
    chans = VehicleChannels(vehicle, context=ctx)
    cols = _Row(columns)
    try:
        for row in (log.tolist() if isinstance(log, np.ndarray) else log):
            if not all(np.isfinite(row[cols.ix[c]]) for c in ("pos_x", "pos_y", "pos_z")):
                continue  # a non-finite state has no pose; the CSV keeps it
            ts = int(round(float(row[cols.ix["t_s"]]) * 1e9))
            for topic, d in topics_of_row(cols, row, thrust_max_N, mode, output):
                chans.publish(topic, d, ts)
    finally:
        chans.close()
        writer.close()
    return {"channels": dict(chans.counts), "messages": int(sum(chans.counts.values()))}


def write_mcap(path: str | Path, log: np.ndarray, columns=LOG_COLUMNS, vehicle: str = "vehicle1",
               thrust_max_N: float = 30.0, mode: str = "OFFLINE", output: str = "torque") -> dict:
    """Write the MCAP of a log (rows of ``columns``) to ``path`` (a temporary name, then renamed); returns its
    message counts per channel (summary.json ``mcap``)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    counts = _record(str(tmp), log, columns, vehicle, thrust_max_N, mode, output)
    os.replace(tmp, path)
    return {"file": path.name, **counts, "bytes": path.stat().st_size}


def mcap_bytes(log: np.ndarray, columns=LOG_COLUMNS, vehicle: str = "vehicle1", thrust_max_N: float = 30.0,
               mode: str = "OFFLINE", output: str = "torque") -> bytes:
    buf = io.BytesIO()
    _record(buf, log, columns, vehicle, thrust_max_N, mode, output)
    return buf.getvalue()


def mcap_of_result(res) -> bytes:
    """The flight.mcap of an offline SimulationResult, in memory (the sweep's ``--mcap``)."""
    return mcap_bytes(res.log, LOG_COLUMNS, thrust_max_N=res.cfg.model.thrust_max_N)


def record_run_folder(res, out_dir: str | Path) -> dict:
    """flight.mcap of a run folder (``out_dir``, where :func:`offboard.runlog.write_run` has put controller.csv)
    from its SimulationResult ``res``: a service flight's (or a streamed log's) rows read back from controller.csv,
    an offline run's from ``res.log``; returns the message counts per channel (summary.json ``mcap``).

    The command line hands this to ``write_run`` (the run folder may not import Foxglove: dependencies point down)."""
    out = Path(out_dir)
    flown = "output" in res.extra  # a service flight (its summary says which output it flew)
    kw = {"vehicle": res.extra.get("vehicle", "vehicle1"), "thrust_max_N": res.cfg.model.thrust_max_N,
          "mode": "OFFBOARD" if flown else "OFFLINE", "output": res.extra.get("output", "torque")}
    if res.log_path is not None or flown:
        columns, rows = csv_rows(out / "controller.csv")
        return write_mcap(out / MCAP_NAME, rows, columns, **kw)
    return write_mcap(out / MCAP_NAME, res.log, LOG_COLUMNS, **kw)
