"""Shared fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / "shared" / "data"
CONFIGS = ROOT / "configs"


@pytest.fixture
def configs_dir() -> Path:
    """The repository's configs/ folder."""
    return CONFIGS
