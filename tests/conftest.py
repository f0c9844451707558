"""Shared fixtures: the bundled config's pipeline and a lockstep mock board."""

from __future__ import annotations

import pytest

from firmware_io.mock import MockBoard
from runbot_hw.config.run_config import load_config
from runbot_hw.config.shipped_files import SHIPPED
from runbot_hw.controller.pipeline import Pipeline
from runbot_hw.daemon.assembly import build_pipeline


@pytest.fixture(scope="session")
def pipeline() -> Pipeline:
    """The mock board's pipeline (config/mock.yaml)."""
    return build_pipeline(load_config(SHIPPED / "config" / "mock.yaml"))


@pytest.fixture
def mock_board() -> MockBoard:
    return MockBoard(lockstep=True)
