from pathlib import Path

import pytest

from offboard.config import load_config

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "configs" / "paper.toml"


@pytest.fixture(scope="session")
def cfg():
    return load_config(PAPER)
