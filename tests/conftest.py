import signal
from pathlib import Path

import pytest

from offboard.config import load_config

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "configs" / "paper.toml"

# A suite started in the background of a non-interactive shell (`make test &`, nohup) inherits SIGINT ignored, and
# an ignored signal stays ignored across exec: every process the tests start would ignore the Ctrl-C that several
# tests send to stop it or to check what a user's Ctrl-C does. A terminal gives SIGINT its default: so do we.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(scope="session")
def cfg():
    return load_config(PAPER)
