"""Fixtures of the documentation tests: a reader's folder beside ../shared/data."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DATA = Path(os.environ.get("POSEKIT_DATA", ROOT.parent / "shared" / "data"))  # as tests/conftest.py


@pytest.fixture
def reader_folder(tmp_path: Path):
    """An empty current folder ``tmp/work`` whose ``../shared/data`` is the real data folder (a
    link), as it is for a user in a clone beside ``shared/``; yields whether the data is there."""
    work = tmp_path / "work"
    work.mkdir()
    have_data = DATA.is_dir()
    if have_data:
        (tmp_path / "shared").mkdir()
        (tmp_path / "shared" / "data").symlink_to(DATA.resolve(), target_is_directory=True)
    old = Path.cwd()
    os.chdir(work)
    try:
        yield have_data
    finally:
        os.chdir(old)

