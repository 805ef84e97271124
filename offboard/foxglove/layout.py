"""The Foxglove layout of docs/foxglove-layout.json, built with the SDK's ``foxglove.layouts``.

``python -m offboard foxglove --write-layout FILE [--vehicle NAME]`` writes it for another vehicle name (the shipped
one is for ``vehicle1``, the service's default and the name recordings of ``simulate`` use). Panels: a 3D scene
that follows the vehicle (frame transform, flown path, reference path and reference pose); the position and
attitude envelopes (e between +rho and -rho per axis); neuron counts; saturation and delta_u per channel; thrust and
torque setpoints; the position error norm.
"""

from __future__ import annotations

import json

from ..control.types import ATTITUDE_AXES, CHANNEL_NAMES, POSITION_AXES

__all__ = ["build_layout", "layout_json"]

_AXIS_COLOURS = ("#e53935", "#43a047", "#1e88e5")


def _envelope_plot(fl, v: str, axes, title: str):
    paths = []
    for a, colour in zip(axes, _AXIS_COLOURS):
        paths.append(fl.PlotSeries(value=f"/{v}/envelope.{a}.e", label=f"e {a}", color=colour))
        for side, label in (("upper", "+rho"), ("lower", "-rho")):
            paths.append(fl.PlotSeries(value=f"/{v}/envelope.{a}.{side}", label=f"{label} {a}", color=colour,
                                       line_style="dashed"))
    return fl.PlotPanel(title=title, config=fl.PlotConfig(paths=paths, show_legend=True))


def _plot(fl, title: str, series: list[tuple[str, str]]):
    return fl.PlotPanel(title=title, config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=path, label=label) for path, label in series], show_legend=True))


def _scene(fl, v: str):
    topics = {
        f"/{v}/path": fl.BaseRendererPosesTopicSettings(visible=True, type="line", line_width=0.05,
                                                       gradient=("#1e88e5", "#1e88e5")),
        f"/{v}/reference_path": fl.BaseRendererPosesTopicSettings(visible=True, type="line", line_width=0.03,
                                                                 gradient=("#9e9e9e", "#9e9e9e")),
        f"/{v}/reference": fl.BaseRendererPoseTopicSettings(visible=True, type="arrow", color="#fb8c00"),
    }
    return fl.ThreeDeePanel(title=f"{v}: pose, path and reference", config=fl.ThreeDeeConfig(
        follow_tf=v, fixed_frame="world", topics=topics))


def build_layout(vehicle: str = "vehicle1"):
    """The layout (a ``foxglove.layouts.Layout``) for one vehicle's channels (:mod:`.channels`)."""
    import foxglove.layouts as fl

    v = vehicle
    right = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(content=_envelope_plot(fl, v, POSITION_AXES, "position envelope: e, +rho, -rho (m)")),
        fl.SplitItem(content=_envelope_plot(fl, v, ATTITUDE_AXES, "attitude envelope: e, +rho, -rho (rad)")),
        fl.SplitItem(content=_plot(fl, "neurons", [(f"/{v}/ssnn/position.neurons", "position network"),
                                                   (f"/{v}/ssnn/attitude.neurons", "attitude network")])),
        fl.SplitItem(content=_plot(fl, "saturation (1 = saturated) and delta_u",
                                   [(f"/{v}/saturation.{c}", c) for c in CHANNEL_NAMES]
                                   + [(f"/{v}/saturation.delta_u.{c}", f"delta_u {c}") for c in CHANNEL_NAMES])),
        fl.SplitItem(content=_plot(fl, "setpoints: thrust (N), torques (N m)",
                                   [(f"/{v}/setpoint.thrust_N", "thrust")]
                                   + [(f"/{v}/setpoint.torque_N_m.{a}", f"torque {a}") for a in ATTITUDE_AXES])),
    ])
    left = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=3, content=_scene(fl, v)),
        fl.SplitItem(proportion=1, content=_plot(fl, "position error |p - p_d| (m)",
                                                 [(f"/{v}/telemetry.position_error_norm_m", "|e_p|")])),
    ])
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=1, content=left), fl.SplitItem(proportion=1, content=right)]))


def layout_json(vehicle: str = "vehicle1") -> str:
    """The layout as the JSON text of docs/foxglove-layout.json (indented, newline at the end)."""
    return json.dumps(json.loads(build_layout(vehicle).to_json()), indent=2) + "\n"
