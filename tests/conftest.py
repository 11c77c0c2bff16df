"""Shared test fixtures: paths to the project's shared test data (never copied in)."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / "shared" / "data"
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def pytest_configure(config):
    config.addinivalue_line("markers", "slow: long-running test (bakes at full resolution, renders)")


@pytest.fixture(scope="session")
def sunbeam_path() -> Path:
    path = SHARED_DATA / "xenopeltis_unicolor_100.png"
    if not path.is_file():
        pytest.fail(f"test data missing: {path} (the shared/ folder must sit beside the repository)")
    return path


@pytest.fixture(scope="session")
def corn_path() -> Path:
    return SHARED_DATA / "elaphe_guttata_100.png"
