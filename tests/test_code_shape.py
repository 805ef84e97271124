"""Size limits of the source (issue 7): no module of offboard/ or simbridge/ over 500 lines, no function over 80.

A compiled kernel may be longer only if it says why: a comment starting ``# length:`` on one of the three lines
above its ``def`` (or its decorator).
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MAX_FILE_LINES = 500
MAX_FUNCTION_LINES = 80


def _sources():
    for pkg in ("offboard", "simbridge"):
        yield from sorted((ROOT / pkg).rglob("*.py"))


def _justified(lines: list[str], node: ast.FunctionDef) -> bool:
    first = min([node.lineno] + [d.lineno for d in node.decorator_list])
    above = lines[max(0, first - 4):first - 1]
    compiled = any("njit" in ast.unparse(d) for d in node.decorator_list)
    return compiled and any(line.strip().startswith("# length:") for line in above)


def test_no_module_is_too_long():
    long = [f"{p.relative_to(ROOT)}: {n} lines" for p in _sources()
            if (n := p.read_text().count("\n")) > MAX_FILE_LINES]
    assert not long, "\n".join(long)


def test_no_function_is_too_long():
    long = []
    for p in _sources():
        text = p.read_text()
        lines = text.splitlines()
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_FUNCTION_LINES and not _justified(lines, node):
                    long.append(f"{p.relative_to(ROOT)}:{node.lineno} {node.name}: {n} lines")
    assert not long, "\n".join(long)


def test_the_limits_are_checked_on_the_real_tree():
    assert sum(1 for _ in _sources()) > 40


def test_one_free_port_helper():
    """A free loopback port is asked of ``offboard.mavlink.udp.free_port`` alone (the service's ``--sim``, the
    test support and bench/ import it), not written again."""
    again = []
    for pkg in ("offboard", "simbridge", "tests", "bench"):
        for p in sorted((ROOT / pkg).rglob("*.py")):
            for node in ast.walk(ast.parse(p.read_text())):
                if isinstance(node, ast.FunctionDef) and "free" in node.name and "port" in node.name \
                        and not node.name.startswith("test_"):
                    again.append(f"{p.relative_to(ROOT)}:{node.lineno} {node.name}")
    assert len(again) == 1 and again[0].startswith("offboard/mavlink/udp.py:"), again


MAX_PARAMETERS = 8
# functions with more parameters, each with its count (self and cls not counted; a generated flat entry of
# offboard.control.bundles is not in the source, and is the one place a wide argument list may live): a new one
# fails, and so does one that grew or shrank. Empty: every kernel takes named bundles or one named buffer.
KNOWN_WIDE: dict[str, int] = {}


def _parameters(node) -> int:
    a = node.args
    names = [x.arg for x in a.posonlyargs + a.args + a.kwonlyargs]
    if names and names[0] in ("self", "cls"):
        names = names[1:]
    return len(names) + (a.vararg is not None) + (a.kwarg is not None)


def _functions(body, prefix=""):
    """(qualified name, node) of every function in ``body``, methods and nested functions included."""
    for node in body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            yield prefix + node.name, node
            yield from _functions(node.body, f"{prefix}{node.name}.")
        elif isinstance(node, ast.ClassDef):
            yield from _functions(node.body, f"{prefix}{node.name}.")
        elif isinstance(node, (ast.If, ast.Try, ast.With)):
            yield from _functions(ast.iter_child_nodes(node), prefix)


def wide_functions(pkgs=("offboard", "simbridge")) -> dict[str, int]:
    """``path:qualified name`` -> parameters, for every function of ``pkgs`` with more than MAX_PARAMETERS."""
    found = {}
    for pkg in pkgs:
        for p in sorted((ROOT / pkg).rglob("*.py")):
            for name, node in _functions(ast.parse(p.read_text()).body):
                if _parameters(node) > MAX_PARAMETERS:
                    found[f"{p.relative_to(ROOT)}:{name}"] = _parameters(node)
    return found


def test_no_function_has_too_many_parameters():
    found = wide_functions()
    new = {k: n for k, n in found.items() if k not in KNOWN_WIDE}
    assert not new, f"functions with more than {MAX_PARAMETERS} parameters (take a bundle or a dataclass): {new}"
    changed = {k: (KNOWN_WIDE[k], found.get(k)) for k in KNOWN_WIDE if found.get(k) != KNOWN_WIDE[k]}
    assert not changed, f"KNOWN_WIDE is out of date (listed, found): {changed}"
