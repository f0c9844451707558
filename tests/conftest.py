"""Shared fixtures: the bundled config's pipeline and a lockstep mock board."""

from __future__ import annotations

import pytest

from firmware_io.mock import MockBoard
from runbot_hw.config import SHIPPED, load_config
from runbot_hw.pipeline import Pipeline
from runbot_hw.session import build_pipeline


@pytest.fixture(scope="session")
def pipeline() -> Pipeline:
    """The mock board's pipeline (config/mock.yaml)."""
    return build_pipeline(load_config(SHIPPED / "config" / "mock.yaml"))


@pytest.fixture
def mock_board() -> MockBoard:
    return MockBoard(lockstep=True)
