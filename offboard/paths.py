"""Where the shipped configuration files are: ``configs/`` of the checkout, installed as ``offboard/configs``.

``offboard/configs`` is a link to the top-level ``configs/`` folder, and ``pyproject.toml`` ships its files as
package data, so the defaults below work in a checkout, in an editable install and after a plain ``pip install .``.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["CONFIG_DIR", "DEFAULT_CONFIG", "DEFAULT_ZENOH_CONFIG", "PACKAGE_PARENT", "shipped_config"]

CONFIG_DIR = Path(__file__).parent / "configs"
DEFAULT_CONFIG = CONFIG_DIR / "paper.toml"  # the paper's study, Table 1-2 and Section IV
DEFAULT_ZENOH_CONFIG = CONFIG_DIR / "zenoh.json5"  # loopback only, multicast and gossip scouting off
PACKAGE_PARENT = Path(__file__).resolve().parents[1]  # the folder holding offboard/ and simbridge/ (for subprocesses)


def shipped_config(name: str) -> Path:
    """A file of the shipped ``configs/`` by name (``paper.toml``, ``zenoh-client.json5`` ...)."""
    return CONFIG_DIR / name
