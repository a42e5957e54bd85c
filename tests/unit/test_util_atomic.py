"""Atomic writes: complete or absent, with the permissions a plain open would give."""

from __future__ import annotations

import os
import stat

import pytest

from posekit.util import atomic
from posekit.util.atomic import atomic_write, atomic_write_text


def test_new_file_gets_the_umask_mode_not_the_temporary_files(tmp_path):
    old = os.umask(0o027)
    try:
        atomic._UMASK = None  # read the umask set above
        atomic_write_text(tmp_path / "a.txt", "x")
    finally:
        os.umask(old)
        atomic._UMASK = None
    assert stat.S_IMODE((tmp_path / "a.txt").stat().st_mode) == 0o640


def test_replaced_file_keeps_its_mode(tmp_path):
    target = tmp_path / "b.txt"
    target.write_text("old")
    target.chmod(0o604)
    atomic_write_text(target, "new")
    assert target.read_text() == "new"
    assert stat.S_IMODE(target.stat().st_mode) == 0o604


def test_failed_write_leaves_nothing(tmp_path):
    target = tmp_path / "c.bin"
    with pytest.raises(RuntimeError), atomic_write(target, "wb") as handle:
        handle.write(b"partial")
        raise RuntimeError("interrupted")
    assert list(tmp_path.iterdir()) == []
