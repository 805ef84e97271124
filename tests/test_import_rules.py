"""The layering of DESIGN 2, checked on the source: every import statement of every module, relative ones resolved.

* ``offboard.control`` (pure maths) imports nothing of the project outside itself but ``offboard.config`` and
  ``offboard.jit``, and no I/O library.
* ``offboard.model`` (plant, scenario, frames) and ``offboard.mavlink`` (the wire vocabulary, signing, the UDP read) are the
  shared layers: they import only themselves, config and jit.
* ``simbridge`` imports of ``offboard`` only the shared layers (and ``offboard.paths``), never the controller or the
  service.
* ``offboard.sweep`` (the offline study at scale) flies through the offline loop (``sim``, ``runlog``, ``mission``,
  the controller registry) and records through ``offboard.foxglove.record``; it never imports the service,
  simbridge, MAVLink or Zenoh.
* ``offboard.foxglove`` reads the published contracts (the recorder's log columns, the Zenoh telemetry schema and
  session helper, the controller's axis names), never the service's internals, the controllers or MAVLink.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

SHARED = ("offboard.config", "offboard.jit", "offboard.paths", "offboard.model", "offboard.mavlink")
IO_LIBRARIES = ("socket", "select", "pymavlink", "zenoh", "subprocess", "threading", "asyncio")

# package prefix -> (allowed project modules, forbidden third-party roots)
RULES = {
    "offboard.control": (("offboard.control", "offboard.config", "offboard.jit"), IO_LIBRARIES),
    "offboard.model": (("offboard.model", "offboard.config", "offboard.jit"), IO_LIBRARIES),
    "offboard.mavlink": (("offboard.mavlink",), ()),
    "simbridge": (("simbridge",) + SHARED, ()),
    "offboard.sweep": (("offboard.sweep", "offboard.sim", "offboard.runlog", "offboard.recorder", "offboard.mission",
                        "offboard.control.registry", "offboard.foxglove.record") + SHARED,
                       ("socket", "pymavlink", "zenoh")),
    "offboard.foxglove": (("offboard.foxglove", "offboard.recorder", "offboard.control.types",
                           "offboard.service.schema", "offboard.service.telemetry") + SHARED, ("pymavlink",)),
}
PROJECT = ("offboard", "simbridge")


def _within(name: str, prefixes) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def imported_modules(source: str, module: str, is_package: bool) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in ``source``, the module being ``module``."""
    package = module if is_package else module.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            # "from . import frames" names a module too: check the longest name
            found += [(node.lineno, f"{name}.{a.name}") for a in node.names]
    return found


def violations_of(source: str, module: str, is_package: bool = False) -> list[str]:
    rule = next((r for prefix, r in RULES.items() if _within(module, (prefix,))), None)
    if rule is None:
        return []
    allowed, forbidden_libs = rule
    out = []
    for line, name in imported_modules(source, module, is_package):
        if _within(name, PROJECT) and not _within(name, allowed):
            out.append(f"{module}:{line} imports {name}")
        elif name.split(".")[0] in forbidden_libs:
            out.append(f"{module}:{line} imports the I/O library {name}")
    return out


def project_modules():
    for pkg in PROJECT:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            rel = path.relative_to(ROOT).with_suffix("")
            parts = list(rel.parts)
            is_package = parts[-1] == "__init__"
            if is_package:
                parts = parts[:-1]
            yield path, ".".join(parts), is_package


def test_the_layers_hold():
    bad = []
    checked = 0
    for path, module, is_package in project_modules():
        bad += violations_of(path.read_text(), module, is_package)
        checked += 1
    assert checked > 30, "the walk found the project's modules"
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("module, source", [
    ("offboard.control.cascade", "from ..model.plant import QuadrotorPlant\n"),
    ("offboard.control.cascade", "from offboard.sim import run_simulation\n"),
    ("offboard.control.envelope", "import offboard.link\n"),
    ("offboard.control.ssnn", "import socket\n"),
    ("offboard.model.plant", "from ..control.numerics import saturate\n"),
    ("simbridge.inner_loop", "from offboard.control.attitude import extract_attitude\n"),
    ("simbridge.bridge", "from offboard import service\n"),
    ("simbridge.vehicle", "from offboard.sim import run_simulation\n"),
    ("offboard.mavlink.signing", "from ..link import MavLink\n"),
    ("offboard.sweep.cells", "from ..service.runner import ServiceRunner\n"),
    ("offboard.sweep.executors", "import zenoh\n"),
    ("offboard.sweep.run", "from simbridge.vehicle import Vehicle\n"),
    ("offboard.foxglove.bridge", "from ..service.flight import FlightLoop\n"),
    ("offboard.foxglove.channels", "from ..control.cascade import SSNNAPPC\n"),
])
def test_a_forbidden_import_is_caught(module, source):
    assert violations_of(source, module), f"{source.strip()!r} in {module} must be refused"


@pytest.mark.parametrize("module, source", [
    ("offboard.control.cascade", "from ..config import Config\nfrom ..jit import njit\nfrom .numerics import sig\n"),
    ("offboard.model.plant", "from ..config import ModelParams\nfrom .scenario import Disturbance\n"),
    ("simbridge.vehicle", "from offboard.model import frames\nfrom offboard.mavlink.protocol import M\n"),
    ("offboard.service", "from .control.registry import make_controller\n"),
    ("offboard.sweep.cells", "from ..sim import run_simulation\nfrom ..foxglove.record import mcap_of_result\n"),
    ("offboard.foxglove.bridge", "from ..service.schema import TOPICS\nfrom ..service.telemetry import open_session\n"),
])
def test_an_allowed_import_passes(module, source):
    assert violations_of(source, module) == []
