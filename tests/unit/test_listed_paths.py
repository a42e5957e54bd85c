"""Paths in list files stay in the list's folder: the ``train`` model list, the ``objpose`` views file."""

from __future__ import annotations

import pytest

from posekit.batch.train_tasks import collect_models
from posekit.errors import DataError
from posekit.io.rgbd_views import read_views
from posekit.util.paths import listed_path


def test_listed_path_keeps_relative_paths_inside_the_folder(tmp_path):
    inside = tmp_path / "lists"
    (inside / "sub").mkdir(parents=True)
    assert listed_path(inside, "sub/a.ply", source="l.txt", line=1) == inside / "sub" / "a.ply"
    assert listed_path(inside, "sub/../b.ply", source="l.txt", line=2) == inside / "sub" / ".." / "b.ply"
    for written in ("../secret.ply", "sub/../../secret.ply", str(tmp_path / "elsewhere.ply")):
        with pytest.raises(DataError, match=r"l.txt:3: .* lies outside the list's folder .*--allow-outside"):
            listed_path(inside, written, source="l.txt", line=3)
        assert listed_path(inside, written, source="l.txt", line=3, allow_outside=True) == inside / written
    (tmp_path / "outside.ply").write_text("x")
    (inside / "link.ply").symlink_to(tmp_path / "outside.ply")  # a symlink out of the folder
    with pytest.raises(DataError, match="link.ply"):
        listed_path(inside, "link.ply", source="l.txt", line=4)


def test_model_list_refuses_dot_dot_unless_allowed(tmp_path):
    folder = tmp_path / "models"
    folder.mkdir()
    (folder / "a.ply").write_text("ply\n")
    (tmp_path / "secret.ply").write_text("ply\n")
    lst = folder / "models.txt"
    lst.write_text("a.ply\n# a comment\n../secret.ply\n")
    with pytest.raises(DataError, match=r"models.txt:3: '../secret.ply' lies outside"):
        collect_models([lst])
    got = collect_models([lst], allow_outside=True)
    assert [p.name for p in got] == ["a.ply", "secret.ply"]


def test_views_file_refuses_dot_dot_unless_allowed(tmp_path):
    folder = tmp_path / "views"
    folder.mkdir()
    good = "rgb0.png depth0.png 0 0 0.5 0 0 0 1"
    (folder / "views.txt").write_text(f"{good}\nrgb1.png ../../etc/depth.png 0 0 0.5 0 0 0 1\n")
    with pytest.raises(DataError, match=r"views.txt:2: '../../etc/depth.png' lies outside"):
        read_views(folder / "views.txt")
    entries = read_views(folder / "views.txt", allow_outside=True)
    assert entries[1].depth == folder / "../../etc/depth.png" and entries[0].rgb == folder / "rgb0.png"
    (folder / "masked.txt").write_text(f"{good} ../mask.png\n")  # the MASK column too
    with pytest.raises(DataError, match="mask.png"):
        read_views(folder / "masked.txt")
