"""The layering of docs/design.md §2, checked on the source: every import statement of every module, relative ones resolved.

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

Every other package and module has its place too, lowest first (each imports only what is below it):

* the base: ``paths``, ``jit``, ``config_schema``, then ``config`` (the one loader);
* beside control, model and MAVLink: ``metrics`` (the summary's figures);
* ``mission`` (plans and limits: config and model's scenario), ``supervision`` (what a supervised run reports),
  ``supervisor`` (judges the controller's output: config, the controller's types, ``supervision``, and the kernels'
  bundles of ``control.bundles``, the start-up allowance of ``control.startup_allowance`` it shares with the
  Simplex switch, and the envelope (18) of ``control.envelope`` it counts against);
* ``recorder`` (one log row, one result), then ``runlog`` (the run folder);
* ``sim`` (the offline loop: controller, plant, mission, recorder, supervisor; no networking) and ``service``
  (the MAVLink loop: the same plus MAVLink and the run folder; never the sweep, Foxglove, the report or simbridge);
* the viewers: ``report`` (run folders), ``watch`` (the Zenoh schema and session helper); and ``__main__`` on top.

:data:`KNOWN_BACK_EDGES` lists the edges that still point the wrong way, each with its way out (none now: the run
folder's flight.mcap writer is handed down by ``__main__``, not imported by ``runlog``); a new one fails
:func:`test_the_layers_hold`, and one that is gone fails :func:`test_the_known_back_edges_are_still_there` (so the
list only shrinks). And no module imports, at run time (inside a function too), a module that imports it back:
:func:`test_no_import_cycles` (an ``if TYPE_CHECKING:`` import is an annotation's, not a dependency).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

SHARED = ("offboard.config", "offboard.jit", "offboard.paths", "offboard.model", "offboard.mavlink")
BASE = ("offboard.paths", "offboard.jit", "offboard.config", "offboard.config_schema", "offboard.config_guards")
IO_LIBRARIES = ("socket", "select", "pymavlink", "zenoh", "subprocess", "threading", "asyncio")
NETWORK = ("socket", "pymavlink", "zenoh")

# package prefix -> (allowed project modules, forbidden third-party roots)
RULES = {
    "offboard.control": (("offboard.control", "offboard.config", "offboard.jit"), IO_LIBRARIES),
    "offboard.model": (("offboard.model", "offboard.config", "offboard.jit"), IO_LIBRARIES),
    # the Simplex switch predicts the coasting vehicle with the plant model's predictor (pure maths as well)
    "offboard.control.simplex": (("offboard.control", "offboard.config", "offboard.jit", "offboard.model.plant",
                                  "offboard.model.predict"), IO_LIBRARIES),
    "offboard.mavlink": (("offboard.mavlink",), ()),
    "simbridge": (("simbridge",) + SHARED, ()),
    "offboard.sweep": (("offboard.sweep", "offboard.sim", "offboard.runlog", "offboard.recorder", "offboard.mission",
                        "offboard.control.registry", "offboard.foxglove.record") + SHARED,
                       ("socket", "pymavlink", "zenoh")),
    "offboard.foxglove": (("offboard.foxglove", "offboard.recorder", "offboard.control.types",
                           "offboard.service.schema", "offboard.service.telemetry") + SHARED, ("pymavlink",)),
    # the base
    "offboard.paths": (("offboard.paths",), IO_LIBRARIES),
    "offboard.jit": (("offboard.jit",), IO_LIBRARIES),
    "offboard.config_schema": (("offboard.config_schema",), IO_LIBRARIES),
    "offboard.config_guards": (("offboard.config_guards", "offboard.config_schema"), IO_LIBRARIES),
    "offboard.config_checks": (("offboard.config_checks",), IO_LIBRARIES),
    "offboard.config": (("offboard.config", "offboard.config_schema", "offboard.config_guards",
                         "offboard.config_checks", "offboard.paths"), IO_LIBRARIES),
    "offboard.metrics": (("offboard.metrics",) + BASE, IO_LIBRARIES),
    # plans and judges
    "offboard.mission": (("offboard.mission", "offboard.model") + BASE, IO_LIBRARIES),
    "offboard.supervision": (("offboard.supervision",) + BASE, IO_LIBRARIES),
    # (and the compiled kernels' calling convention, control.bundles; the envelope (18) as printed, control.envelope)
    "offboard.supervisor": (("offboard.supervisor", "offboard.supervision", "offboard.control.types",
                             "offboard.control.bundles", "offboard.control.startup_allowance",
                             "offboard.control.envelope") + BASE, IO_LIBRARIES),
    # what a flight records, and the run folder
    "offboard.recorder": (("offboard.recorder", "offboard.supervision", "offboard.control.types", "offboard.metrics")
                          + BASE, IO_LIBRARIES),
    "offboard.runlog": (("offboard.runlog", "offboard.recorder", "offboard.metrics", "offboard.control.types") + BASE,
                        NETWORK),
    # the two loops
    # sim builds the estimate's front ends itself (the fast-step one is handed the plant model's predictor, which
    # control may not import)
    # the setpoint encoder (what the service sends; the offline loop sends the same): the limits, the hover thrust
    # estimate, the inner loop's identification ([tuning] auto), the controller's types, the frames
    "offboard.setpoints": (("offboard.setpoints", "offboard.control.limits", "offboard.control.hover",
                            "offboard.control.inner_loop_fit",
                            "offboard.control.types", "offboard.model") + BASE, IO_LIBRARIES),
    "offboard.sim": (("offboard.sim", "offboard.setpoints", "offboard.control.registry", "offboard.control.types",
                      "offboard.control.estimator", "offboard.control.cascade", "offboard.model",
                      "offboard.mission", "offboard.recorder", "offboard.supervision", "offboard.supervisor",
                      "offboard.metrics") + BASE, IO_LIBRARIES),
    # beside the registry, the pure laws the service applies to what it sends and receives: the setpoint limits,
    # the hover thrust estimate and the follow monitor
    "offboard.service": (("offboard.service", "offboard.setpoints", "offboard.control.registry", "offboard.control.types",
                          "offboard.control.limits", "offboard.control.hover", "offboard.control.follow",
                          "offboard.mavlink", "offboard.model", "offboard.mission", "offboard.recorder",
                          "offboard.runlog", "offboard.supervision", "offboard.supervisor", "offboard.metrics")
                         + BASE, ()),
    # the viewers, and the command line on top
    "offboard.report": (("offboard.report", "offboard.control.types", "offboard.recorder", "offboard.metrics") + BASE,
                        NETWORK),
    "offboard.watch": (("offboard.watch", "offboard.service.schema", "offboard.service.telemetry") + BASE,
                       ("pymavlink",)),
    "offboard.__main__": (("offboard",), ()),
    "offboard": ((), IO_LIBRARIES),  # the package's __init__ only (an exact rule): it imports nothing of ours
}
EXACT_ONLY = ("offboard",)  # rules for that module alone, not for the modules under it
PROJECT = ("offboard", "simbridge")

# (module prefix, imported prefix) -> the way out: edges that still point the wrong way (none now; a new one is
# fixed, not listed)
KNOWN_BACK_EDGES: dict[tuple[str, str], str] = {}


def _within(name: str, prefixes) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def _type_checking(node) -> bool:
    """``if TYPE_CHECKING:`` (or ``typing.TYPE_CHECKING``): imports for annotations only."""
    return isinstance(node, ast.If) and ast.unparse(node.test) in ("TYPE_CHECKING", "typing.TYPE_CHECKING")


def _nodes(tree, runtime: bool):
    """Every node of ``tree``; with ``runtime``, none under an ``if TYPE_CHECKING:``."""
    todo = [tree]
    while todo:
        node = todo.pop()
        yield node
        todo += [n for n in ast.iter_child_nodes(node) if not (runtime and _type_checking(n))]


def imported_modules(source: str, module: str, is_package: bool, runtime: bool = False) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in ``source``, the module being ``module``; ``runtime``: not
    those under ``if TYPE_CHECKING:``."""
    package = module if is_package else module.rpartition(".")[0]
    found = []
    for node in _nodes(ast.parse(source), runtime):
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


def rule_for(module: str):
    """The module's rule: the longest prefix of it that has one (an EXACT_ONLY rule for that module alone)."""
    found = [p for p in RULES if module == p or (p not in EXACT_ONLY and _within(module, (p,)))]
    return RULES[max(found, key=len)] if found else None


def _known(module: str, name: str) -> bool:
    return any(_within(module, (m,)) and _within(name, (n,)) for m, n in KNOWN_BACK_EDGES)


def violations_of(source: str, module: str, is_package: bool = False, known: bool = True) -> list[str]:
    """The imports of ``source`` (the text of ``module``) its rule refuses; ``known``: pass the known back-edges."""
    rule = rule_for(module)
    if rule is None:
        return []
    allowed, forbidden_libs = rule
    out = []
    for line, name in imported_modules(source, module, is_package):
        if _within(name, PROJECT) and not _within(name, allowed) and not (known and _known(module, name)):
            out.append(f"{module}:{line} imports {name}")
        elif name.split(".")[0] in forbidden_libs:
            out.append(f"{module}:{line} imports the I/O library {name}")
    return out


def project_modules(root: Path = ROOT):
    """(path, module name, is a package) of every module of the project's packages under ``root``."""
    for pkg in PROJECT:
        for path in sorted((root / pkg).rglob("*.py")):
            rel = path.relative_to(root).with_suffix("")
            parts = list(rel.parts)
            is_package = parts[-1] == "__init__"
            if is_package:
                parts = parts[:-1]
            yield path, ".".join(parts), is_package


def layer_violations(root: Path = ROOT) -> tuple[list[str], int]:
    """The refused imports of every module under ``root``, and how many modules were read."""
    bad, checked = [], 0
    for path, module, is_package in project_modules(root):
        bad += violations_of(path.read_text(), module, is_package)
        checked += 1
    return bad, checked


def tree_cycles(root: Path = ROOT) -> list[list[str]]:
    """The import cycles (lazy imports included) of the modules under ``root``."""
    return cycles(import_graph({module: (path.read_text(), pkg) for path, module, pkg in project_modules(root)}))


def test_the_layers_hold():
    bad, checked = layer_violations()
    assert checked > 30, "the walk found the project's modules"
    assert not bad, "\n".join(bad)


def test_every_module_has_a_rule():
    ruleless = [module for _, module, _ in project_modules() if rule_for(module) is None]
    assert not ruleless, f"modules no import rule covers: {ruleless}"


def test_the_known_back_edges_are_still_there():
    """Each listed exception is still needed: once an edge is gone, its entry goes too (the list only shrinks)."""
    still = set()
    for path, module, is_package in project_modules():
        for line in violations_of(path.read_text(), module, is_package, known=False):
            name = line.split(" imports ", 1)[1]
            still |= {edge for edge in KNOWN_BACK_EDGES if _within(module, (edge[0],)) and _within(name, (edge[1],))}
    assert still == set(KNOWN_BACK_EDGES), f"no longer back-edges, remove them: {set(KNOWN_BACK_EDGES) - still}"


def import_graph(sources: dict) -> dict:
    """module -> the project modules it imports at run time; ``sources``: module -> (text, is_package). A name that
    is not a module (``from .plant import PlantParams``) stands for the longest module it starts with."""
    def module_of(name):
        while name and name not in sources:
            name = name.rpartition(".")[0]
        return name
    return {m: {module_of(n) for _, n in imported_modules(text, m, pkg, runtime=True) if module_of(n) not in ("", m)}
            for m, (text, pkg) in sources.items()}


def cycles(graph: dict) -> list[list[str]]:
    """The import cycles of ``graph``: its strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_no_import_cycles():
    found = tree_cycles()
    assert not found, f"import cycles (a lazy import inside a function counts): {found}"


def test_the_walk_fails_on_a_planted_back_edge_and_a_planted_lazy_cycle(tmp_path):
    """The same walk as test_the_layers_hold and test_no_import_cycles, over a copy of the tree with two mistakes
    planted: the recorder importing the supervisor (a back-edge that once was), and the sweep's run and digest
    importing each other, one of them inside a function (a cycle behind a lazy import). Both are found; the copy
    without them passes, so the walk, not the plant, is what fails."""
    import shutil

    for pkg in PROJECT:
        shutil.copytree(ROOT / pkg, tmp_path / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    assert layer_violations(tmp_path)[0] == [] and tree_cycles(tmp_path) == [], "the copy holds as the tree does"
    recorder, run, digest = (tmp_path / "offboard" / f for f in ("recorder.py", "sweep/run.py", "sweep/digest.py"))
    recorder.write_text(recorder.read_text() + "\nfrom .supervisor import Supervisor\n")
    run.write_text(run.read_text() + "\nfrom .digest import write_digest\n")
    digest.write_text(digest.read_text() + "\n\ndef _later():\n    from . import run\n    return run\n")
    bad, _ = layer_violations(tmp_path)
    assert [line for line in bad if "offboard.recorder:" in line and "offboard.supervisor" in line], bad
    assert ["offboard.sweep.digest", "offboard.sweep.run"] in tree_cycles(tmp_path)


def test_a_lazy_import_cycle_is_caught():
    sources = {"offboard.model.plant": ("def f():\n    from . import plant_kernel\n", False),
               "offboard.model.plant_kernel": ("from .plant import plant_derivative\n", False),
               "offboard.model.predict": ("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                                          "    from .plant_kernel import fused_step\n", False)}
    assert cycles(import_graph(sources)) == [["offboard.model.plant", "offboard.model.plant_kernel"]]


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
    # every layer against what sits above it
    ("offboard.config", "from .model.plant import QuadrotorPlant\n"),
    ("offboard.config_schema", "from .config import load_config\n"),
    ("offboard.paths", "from .config import load_config\n"),
    ("offboard.metrics", "from .recorder import FlightRecorder\n"),
    ("offboard.mission.plan", "from ..service.flight import FlightLoop\n"),
    ("offboard.mission.limits", "from ..sim import run_simulation\n"),
    ("offboard.supervisor", "from .recorder import FlightRecorder\n"),
    ("offboard.recorder", "from .supervisor import Supervisor\n"),
    ("offboard.supervision", "from .supervisor import Supervisor\n"),
    ("offboard.supervisor", "from .control.cascade import SSNNAPPC\n"),
    ("offboard.recorder", "from .runlog import write_run\n"),
    ("offboard.recorder", "from .foxglove.record import mcap_of_result\n"),
    ("offboard.runlog", "from .sim import run_simulation\n"),
    ("offboard.runlog", "from .foxglove.bridge import Bridge\n"),
    ("offboard.runlog", "from .foxglove.record import record_run_folder\n"),  # the command line hands it in
    ("offboard.service.runner", "from ..foxglove.record import record_run_folder\n"),
    ("offboard.runlog", "import zenoh\n"),
    ("offboard.sim", "from .service.runner import run_service\n"),
    ("offboard.sim", "from .runlog import write_run\n"),
    ("offboard.sim", "import socket\n"),
    ("offboard.service.flight", "from ..sweep import run_sweep\n"),
    ("offboard.service.runner", "from ..foxglove.bridge import Bridge\n"),
    ("offboard.service.runner", "from ..sim import run_simulation\n"),
    ("offboard.service.simproc", "from simbridge.bridge import SimBridge\n"),
    ("offboard.service.flight", "from ..control.cascade import SSNNAPPC\n"),
    ("offboard.report.run", "from ..service.runner import ServiceRun\n"),
    ("offboard.watch", "from .service.runner import ServiceRun\n"),
    ("offboard", "import offboard.service\n"),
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
    ("offboard.__main__", "from .foxglove.record import record_run_folder\n"),  # it hands the run folder the writer
    ("offboard.service.runner", "from ..runlog import write_run\nfrom ..mavlink.signing import KeyFile\n"),
    ("offboard.sim", "from .mission import load_mission\nfrom .supervisor import Supervisor\n"),
    ("offboard.__main__", "from .sweep import run_sweep\nfrom .foxglove.bridge import foxglove_command\n"),
    ("offboard.mission.start", "from ..model.scenario import initial_state\n"),
])
def test_an_allowed_import_passes(module, source):
    assert violations_of(source, module) == []
