"""Shared fixtures: the bundled config's pipeline and a lockstep mock board; board locks in a
folder of the session's own."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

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


@pytest.fixture(scope="session")
def simulated_walk(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The log of a 2 s simulated trial (seed 2): the log tools' real input."""
    from runbot_hw.cli import main

    folder = tmp_path_factory.mktemp("walk")
    assert main(["-q", "sim", "--duration", "2", "--seed", "2", "--log-dir", str(folder)]) == 0
    (log,) = folder.glob("*.mcap")
    return log


@pytest.fixture
def mock_records(pipeline: Pipeline):  # type: ignore[no-untyped-def]
    """A function: the records of ``n`` ticks of a lockstep mock board through the pipeline."""

    def run(n: int) -> list:  # type: ignore[type-arg]
        board = MockBoard(lockstep=True).open()
        state, records = pipeline.initial_state(), []
        for _ in range(n):
            record, state = pipeline.step(board.read(), state)
            board.write(record.command)
            records.append(record)
        return records

    return run


@pytest.fixture
def mock_board() -> MockBoard:
    return MockBoard(lockstep=True)


@pytest.fixture(autouse=True, scope="session")
def private_board_locks(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """Board lock files (firmware_io.locks) in this test run's own folder, for the children it
    starts too: other test runs on the machine lock the same emulated devices' keys."""
    before = os.environ.get(LOCK_DIR_ENV)
    os.environ[LOCK_DIR_ENV] = str(tmp_path_factory.mktemp("board-locks"))
    yield
    if before is None:
        os.environ.pop(LOCK_DIR_ENV, None)
    else:
        os.environ[LOCK_DIR_ENV] = before
