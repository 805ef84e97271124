"""Where measurement noise enters SSNN-APPC, and what the fix does: docs/results/estimate.md "Where the noise enters" (the figure and its table).

For each stage of the cascade (26) -> (27) -> (38) -> (27) -> (41) -> (27) -> (47), the standard deviation of
(noisy twin - clean controller) along the same noiseless flight (open loop: the twin's outputs are never applied),
with white estimate noise only (the realistic profile's 2 mm, 1 cm/s, 2 mrad, 5 mrad/s, at 1 kHz, so that only the
cascade's amplification is measured):

    python bench/noise_chain.py                       # x500.toml, figure8, 3-8 s; writes docs/figures/noise_chain.png
    python bench/noise_chain.py --config configs/paper.toml --mission paper

Two rows: the paper's cascade as printed (no Kalman front end, no linear zones), and the file's own noise
robustness ([estimator] kind = "kalman", [filter] linear_zone). Each stage's number is printed as a Markdown table.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from offboard.config import load_config  # noqa: E402
from offboard.control.registry import make_controller  # noqa: E402
from offboard.control.types import Reference, VehicleState  # noqa: E402
from offboard.mission import load_mission, start_mission  # noqa: E402
from offboard.model.noise import MeasurementNoise  # noqa: E402
from offboard.model.plant import PlantParams, QuadrotorPlant  # noqa: E402
from offboard.model.scenario import disturbance_from_config, initial_state  # noqa: E402

WHITE = ["noise.profile=none", "noise.position_m=0.002", "noise.velocity_m_s=0.01", "noise.attitude_rad=0.002",
         "noise.rate_rad_s=0.005"]
PAPER = ["estimator.kind=none", "filter.linear_zone=[0,0,0,0,0,0,0,0,0]"]
# (label, unit, how to read it from the controller after a step)
STAGES = [
    ("position error e_p1", "m", lambda c, o: o.internals.position_error_m),
    ("virtual control z_p (26)", "m/s", lambda c, o: o.internals.virtual_velocity_m_s),
    ("filter derivative of z_p (27)", "m/s^2", lambda c, o: c.filter_p.zhat_dot),
    ("Theta_d (38)", "rad", lambda c, o: o.desired_euler_rad),
    ("filter derivative of Theta_d (27)", "rad/s", lambda c, o: c.filter_ref.zhat_dot),
    ("rate command hat z_a (41), (27)", "rad/s", lambda c, o: c.filter_a.zhat),
    ("filter derivative of z_a (27)", "rad/s^2", lambda c, o: c.filter_a.zhat_dot),
    ("torque demand (47)", "N m", lambda c, o: o.torque_demand_N_m),
]


def _inner(ctrl):
    return getattr(ctrl, "inner", ctrl)


def chain(config: Path, mission: str, extra: list[str], window: tuple[float, float]) -> list[float]:
    """Per stage: the standard deviation of (noisy - clean) over the window, open loop: one controller flies the
    vehicle on the true state; a twin, built the same, sees the same state plus the white estimate noise, and its
    outputs are never applied. So the numbers are the cascade's own amplification, not a diverging flight."""
    cfg = load_config(config, ["noise.profile=none"] + extra)
    noisy_cfg = load_config(config, WHITE + extra)
    dt, x0 = cfg.scenario.dt_s, initial_state(cfg.scenario)
    source = start_mission(load_mission(mission), cfg, 0.0, x0[0:3], x0[3:6], float(x0[8]))
    clean, twin = make_controller("ssnn-appc", cfg), make_controller("ssnn-appc", noisy_cfg)
    plant = QuadrotorPlant(PlantParams.from_model(cfg.plant), x0, dt, disturbance_from_config(cfg))
    noise = MeasurementNoise(noisy_cfg.noise, dt)
    ref, st, st_n, rows = Reference(), VehicleState(), VehicleState(), []
    for k in range(int(round(window[1] / dt))):
        t = k * dt
        source.sample(t, ref)
        st.set_from_vector(plant.x)
        st_n.set_from_vector(noise.measure(plant.x, t))
        out = clean.update(t, st, ref)
        row = np.concatenate([np.asarray(get(_inner(clean), out), dtype=float) for _, _, get in STAGES])
        out_n = twin.update(t, st_n, ref)
        row_n = np.concatenate([np.asarray(get(_inner(twin), out_n), dtype=float) for _, _, get in STAGES])
        if t >= window[0]:
            rows.append(row_n - row)
        plant.step(out.thrust_N, out.torque_N_m)
    d = np.array(rows)
    return [float(np.std(d[:, 3 * i:3 * i + 3])) for i in range(len(STAGES))]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", type=Path, default=ROOT / "configs" / "airframes" / "x500.toml")
    ap.add_argument("--mission", default="figure8")
    ap.add_argument("--window", type=float, nargs=2, default=(3.0, 8.0), metavar=("T0", "T1"))
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "figures" / "noise_chain.png")
    a = ap.parse_args(argv)
    rows = {"paper cascade (no fix)": chain(a.config, a.mission, PAPER, tuple(a.window)),
            "Kalman front end + linear zones": chain(a.config, a.mission, [], tuple(a.window))}
    print(f"| stage | unit | {' | '.join(rows)} |\n|---|---|" + "---|" * len(rows))
    for i, (label, unit, _) in enumerate(STAGES):
        print(f"| {label} | {unit} | " + " | ".join(f"{v[i]:.3g}" for v in rows.values()) + " |")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(9, 4.2))
    x = np.arange(len(STAGES))
    for j, (name, vals) in enumerate(rows.items()):
        ax.bar(x + (j - 0.5) * 0.38, vals, 0.38, label=name)
    ax.set_yscale("log")
    ax.set_xticks(x, [f"{s[0]}\n[{s[1]}]" for s in STAGES], rotation=35, ha="right", fontsize=8)
    ax.set_ylabel("std of (noisy twin - clean), open loop")
    ax.set_title(f"Where 2 mm / 1 cm/s / 2 mrad / 5 mrad/s of estimate noise goes ({a.config.stem}, {a.mission}, "
                 f"{a.window[0]:g}-{a.window[1]:g} s)", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    a.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(a.out, dpi=110)
    print(f"figure: {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
