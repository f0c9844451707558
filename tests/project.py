"""Where the source tree is, for tests that read its files (golden logs, C sources, docs)."""

from pathlib import Path

PROJECT_ROOT = Path(__file__).resolve().parents[1]
