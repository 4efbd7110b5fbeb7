"""Fixtures shared by the test modules."""

from __future__ import annotations

import pytest
from rig_procs import Procs


@pytest.fixture
def procs():
    """The emulator and ``smaweb run`` subprocesses a test starts, killed at its end."""
    ps = Procs()
    yield ps
    ps.close()
