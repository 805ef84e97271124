"""The first hour's commands as a new user types them, taken from the README itself (docs/first-hour.md lists
every first-hour item and the test that holds it). Fast: the command lines are parsed and resolved as the service
resolves them; nothing is flown here (the flights are the other tests')."""

from __future__ import annotations

import shlex
from pathlib import Path

from offboard.__main__ import _parser, _service_options
from offboard.config import load_config
from offboard.service.runner import for_output

ROOT = Path(__file__).resolve().parents[1]


def _readme_command(contains: str) -> list[str]:
    """The README's one ``python -m offboard ...`` line that contains ``contains``, as argv (its comment dropped)."""
    lines = [line for line in (ROOT / "README.md").read_text().splitlines()
             if line.startswith("python -m offboard ") and contains in line]
    assert len(lines) == 1, f"the README has {len(lines)} such lines: {lines}"
    return shlex.split(lines[0], comments=True)[3:]


def test_the_readmes_x500_example_switched_to_attitude_flies_the_frames_overlay(monkeypatch, capsys):
    """The README's x500 example with --output attitude (what a new user tries next) takes x500_autopilot.toml, the
    file fitted to an autopilot's own loop, and says so; the torque example keeps the frame file."""
    monkeypatch.chdir(ROOT)
    argv = _readme_command("configs/airframes/x500.toml")
    assert argv[argv.index("--output") + 1] == "torque"
    for output, flown in (("torque", "x500.toml"), ("attitude", "x500_autopilot.toml")):
        args = list(argv)
        args[args.index("--output") + 1] = output
        opts = _service_options(_parser().parse_args(args))
        opts, cfg = for_output(opts, load_config(opts.config, opts.overrides))
        assert opts.config.name == flown and Path(cfg.source).name == flown, (output, opts.config)
        said = capsys.readouterr().out
        assert (f"flying {opts.config}" in said) == (output == "attitude"), said
