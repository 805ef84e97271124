"""Where the shipped configuration files are: ``configs/`` of the checkout, installed as ``offboard/configs``.

``offboard/configs`` is a link to the top-level ``configs/`` folder, and ``pyproject.toml`` ships its files as
package data, so the defaults below work in a checkout, in an editable install and after a plain ``pip install .``.
"""

from __future__ import annotations

import time
from pathlib import Path

__all__ = ["CONFIG_DIR", "DEFAULT_CONFIG", "DEFAULT_ZENOH_CONFIG", "PACKAGE_PARENT", "new_run_dir", "shipped_config"]

CONFIG_DIR = Path(__file__).parent / "configs"
DEFAULT_CONFIG = CONFIG_DIR / "paper.toml"  # the paper's study, Table 1-2 and Section IV
DEFAULT_ZENOH_CONFIG = CONFIG_DIR / "zenoh.json5"  # loopback only, multicast and gossip scouting off
PACKAGE_PARENT = Path(__file__).resolve().parents[1]  # the folder holding offboard/ and simbridge/ (for subprocesses)


def shipped_config(name: str) -> Path:
    """A file of the shipped ``configs/`` by name (``paper.toml``, ``zenoh-client.json5`` ...)."""
    return CONFIG_DIR / name


def new_run_dir(parent: Path, stem: str, max_tries: int = 1000) -> Path:
    """A run folder made here that did not exist: ``parent/stem-YYYYmmdd-HHMMSS``, then ``...-2``, ``...-3`` if
    that is taken (made, not only named, so two runs started in the same second get two folders)."""
    base = f"{stem}-{time.strftime('%Y%m%d-%H%M%S')}"
    parent.mkdir(parents=True, exist_ok=True)
    for n in range(1, max_tries + 1):
        path = parent / (base if n == 1 else f"{base}-{n}")
        try:
            path.mkdir()
        except FileExistsError:
            continue
        return path
    raise FileExistsError(f"no free run folder name {base}-N under {parent} in {max_tries} tries")
