"""One airframe name per frame: the service given an airframe file flies its ``*_autopilot.toml`` overlay for the
outputs whose inner loop is the autopilot's (attitude, rates), says so on stdout, and the built-in vehicle gets the
same file; the torque output, the overlay itself, and ``--set airframe.autopilot_overlay='""'`` fly what was
given."""

from __future__ import annotations

from pathlib import Path

import pytest

from offboard.config import load_config
from offboard.service.options import ServiceOptions
from offboard.service.runner import for_output
from offboard.service.simproc import SimProcess

FRAMES = Path(__file__).resolve().parents[1] / "configs" / "airframes"


def _fly(name: str, output: str, *sets: str, quiet: bool = False):
    opts = ServiceOptions(config=FRAMES / name, output=output, overrides=sets, sim=True, quiet=quiet)
    return for_output(opts, load_config(opts.config, opts.overrides))


@pytest.mark.parametrize("frame", ["x500", "sih", "ardupilot_quad"])
@pytest.mark.parametrize("output", ["attitude", "rates"])
def test_an_output_through_the_autopilot_flies_the_frames_overlay_and_says_so(frame, output, capsys):
    opts, cfg = _fly(f"{frame}.toml", output)
    overlay = FRAMES / f"{frame}_autopilot.toml"
    assert opts.config == overlay and cfg.source == str(overlay)
    assert cfg.envelope.rho_inf.tolist() == load_config(overlay).envelope.rho_inf.tolist()
    assert cfg.airframe.name == load_config(FRAMES / f"{frame}.toml").airframe.name  # the same frame's name
    said = capsys.readouterr()
    assert f"flying {overlay}" in said.out and said.err == ""
    assert str(overlay) in SimProcess.for_service(opts, 0.001).cmd, "the built-in vehicle flies the same file"


@pytest.mark.parametrize("name, output, sets", [
    ("x500.toml", "torque", ()),  # the frame file is the torque output's
    ("x500_autopilot.toml", "attitude", ()),  # the overlay asked for by name
    ("x500.toml", "attitude", ("airframe.autopilot_overlay=\"\"",)),  # the file as it is, on request
    ("../paper.toml", "attitude", ()),  # no overlay: the paper's frame
])
def test_otherwise_the_file_given_is_flown(name, output, sets, capsys):
    opts, cfg = _fly(name, output, *sets)
    assert opts.config == FRAMES / name and cfg.source == str(FRAMES / name)
    assert "flying" not in capsys.readouterr().out


def test_quiet_says_nothing_but_still_takes_the_overlay(capsys):
    opts, _ = _fly("x500.toml", "attitude", quiet=True)
    assert opts.config.name == "x500_autopilot.toml" and capsys.readouterr().out == ""
