"""Shared test fixtures: paths to the project's shared test data (never copied in)."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / "shared" / "data"
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def pytest_configure(config):
    config.addinivalue_line("markers", "slow: long-running test (bakes at full resolution, renders)")
    config.addinivalue_line("markers", "every_version: a slow test of what differs between Blender versions (render "
                                       "paths, shadows, the world, saved files): run on every tested Blender")


@pytest.fixture(scope="session")
def sunbeam_path() -> Path:
    path = SHARED_DATA / "xenopeltis_unicolor_100.png"
    if not path.is_file():
        pytest.fail(f"test data missing: {path} (the shared/ folder must sit beside the repository)")
    return path


@pytest.fixture(scope="session")
def corn_path() -> Path:
    return SHARED_DATA / "elaphe_guttata_100.png"


@pytest.fixture
def read_only_folder(tmp_path):
    """A folder nobody may write into: mode 0555, and for root (who ignores modes) the immutable attribute."""
    folder = tmp_path / "locked"
    folder.mkdir()
    folder.chmod(0o555)
    immutable = os.geteuid() == 0
    if immutable and subprocess.run(["chattr", "+i", str(folder)], capture_output=True).returncode != 0:
        pytest.skip("root cannot make a folder read-only here (no chattr +i)")
    try:
        yield folder
    finally:
        if immutable:
            subprocess.run(["chattr", "-i", str(folder)], check=True)
        folder.chmod(0o755)
