"""Shared fixtures: the bundled config's pipeline and a lockstep mock board; board locks in a
folder of the session's own."""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

from firmware_io.locks import LOCK_DIR_ENV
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


@pytest.fixture(autouse=True, scope="session")
def private_board_locks(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """Board lock files (firmware_io.locks) in this session's own folder, for the children it
    starts too: other test runs on the machine lock the same emulated devices' keys."""
    before = os.environ.get(LOCK_DIR_ENV)
    os.environ[LOCK_DIR_ENV] = str(tmp_path_factory.mktemp("board-locks"))
    yield
    if before is None:
        os.environ.pop(LOCK_DIR_ENV, None)
    else:
        os.environ[LOCK_DIR_ENV] = before
