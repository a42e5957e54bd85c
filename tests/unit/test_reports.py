"""report.md and report.html of the results folders: units from key suffixes, tables not JSON,
every figure linked and embedded, and the page rendered by headless Chromium."""

from __future__ import annotations

import base64
import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from chromium_page import REQUIRE_VARIABLE, chromium_path, load_page, require_chromium

from posekit.apps.report_html import markdown_to_html
from posekit.apps.report_md import (
    format_value,
    label_and_unit,
    link_missing_figures,
    metrics_tables,
    settings_changes,
)
from posekit.apps.run_folder import finish_run, open_run
from posekit.mapping.map_io import encode_png


def _png(path: Path, h: int = 6, w: int = 9) -> bytes:
    data = encode_png(np.arange(h * w, dtype=np.uint8).reshape(h, w) * 4)
    path.write_bytes(data)
    return data


@pytest.mark.parametrize(("key", "label", "unit"), [
    ("path_length_m", "path length", "m"), ("slam_cpu_s", "slam cpu", "s"), ("rot_mean_deg", "rot mean", "°"),
    ("rate_hz", "rate", "Hz"), ("share_percent", "share", "%"), ("speed_m_s", "speed", "m/s"),
    ("err_cm", "err", "cm"), ("yaw_rad", "yaw", "rad"), ("peak_rss_mib", "peak rss", "MiB"),
    ("scans", "scans", ""), ("over_0_5_m", "over 0 5 m", ""), ("seconds", "seconds", "s"),
    ("icp_ms_median", "icp median", "ms")])
def test_units_from_key_suffixes(key, label, unit):
    assert label_and_unit(key) == (label, unit)


def test_values_formatted_to_four_digits():
    assert [format_value(v) for v in (0.0123456, 41.16312, 12345.6, 2.5e-7, True, None, 7, float("inf"))] == \
        ["0.01235", "41.16", "12346", "2.500e-07", "yes", "—", "7", "∞"]


def test_metrics_become_tables_with_units_never_json():
    metrics = {"path_length_m": 515.25, "scans": 120, "timings_s": {"odometry": 1.5, "map_render": 0.25},
               "counts": {"odometry_status": {"ok": 118, "failed": 2}},
               "worst": [{"t1": 1.0, "t2": 2.0, "trans_m": 0.5}] * 20, "errors_m": list(np.linspace(0, 1, 50)),
               "messages": [f"note {k}" for k in range(12)]}
    text = "\n".join(metrics_tables(metrics))
    assert "| path length | 515.2 | m |" in text
    assert "| odometry | 1.5 | s |" in text  # the unit of timings_s goes to its values
    assert "#### Metrics: counts: odometry status" in text and "| ok | 118 |  |" in text
    assert "| t1 | t2 | trans (m) |" in text and "… 5 more rows in metrics.json." in text
    assert "| errors | 50 values: 0 … 1, mean 0.5 | m |" in text
    assert "- note 9" in text and "- … 2 more in metrics.json" in text and "note 10" not in text
    assert "{" not in text and "[" not in text  # no JSON pasted
    pose = "\n".join(metrics_tables({"T_camera_model": np.eye(4).tolist()}))
    assert "### T camera model" in pose and "| row | 0 | 1 | 2 | 3 |" in pose and "| 2 | 0 | 0 | 1 | 0 |" in pose


@dataclass(frozen=True)
class _Inner:
    cell_m: float = 0.05


@dataclass(frozen=True)
class _Settings:
    method: str = "lm"
    inner: _Inner = field(default_factory=_Inner)


def test_settings_that_differ_from_the_defaults():
    assert settings_changes(_Settings()) == []
    assert settings_changes(_Settings(method="gn", inner=_Inner(0.1))) == [("method", "gn", "lm"),
                                                                             ("inner.cell_m", 0.1, 0.05)]
    assert settings_changes({"a": 1}) is None
    deep = "\n".join(metrics_tables({"a": {"b": {"c": {"d_m": 1.0}}}}))
    assert "| c: d | 1 | m |" in deep


def test_finish_run_writes_a_generic_report_linking_every_figure(tmp_path):
    results = open_run(tmp_path, "probe", _Settings(method="gn"))
    _png(results.file("a_plot.png"))
    _png(results.file("sub/b.png"))
    finish_run(results, {"rmse_m": 0.125, "nested": {"rate_hz": 40.0}})
    text = (results.path / "report.md").read_text()
    assert text.startswith("# posekit probe: ")
    assert "| `method` | gn | lm |" in text
    assert "| rmse | 0.125 | m |" in text and "### Metrics: nested" in text and "| rate | 40 | Hz |" in text
    assert "![a plot](a_plot.png)" in text and "![b](sub/b.png)" in text
    page = (results.path / "report.html").read_text()
    assert page.count("<img ") == 2 and "src=\"data:image/png;base64," in page


def test_own_report_gets_its_unlinked_figures(tmp_path):
    results = open_run(tmp_path, "probe", _Settings())
    _png(results.file("linked.png"))
    _png(results.file("forgotten.png"))
    results.write_text("report.md", "# Mine\n\n![linked](linked.png)\n")
    finish_run(results, {})
    text = (results.path / "report.md").read_text()
    assert text.startswith("# Mine") and text.count("linked.png") == 1
    assert "## More figures" in text and "![forgotten](forgotten.png)" in text
    assert link_missing_figures(results.path, text) == text  # complete: nothing more to add


def test_markdown_subset_to_html(tmp_path):
    data = _png(tmp_path / "fig.png")
    md = ("# Title `x`\n\nSome **bold** text, [a link](trajectory.tum).\n\n| a | b (m) |\n|---|---:|\n"
          "| x \\| y | 1.5 |\n\n- one\n- two `c<d>`\n\n1. first\n2. second\n\n```\n{\"raw\": <1>}\n```\n\n"
          "![the figure](fig.png)\n\n![gone](missing.png)\n")
    page = markdown_to_html(md, base=tmp_path)
    assert "<title>Title x</title>" in page and "<h1>Title <code>x</code></h1>" in page
    assert "<p>Some <strong>bold</strong> text, <a href=\"trajectory.tum\">a link</a>.</p>" in page
    assert "<th>a</th><th>b (m)</th>" in page and "<td>x | y</td><td class=\"r\">1.5</td>" in page
    assert "<ul><li>one</li><li>two <code>c&lt;d&gt;</code></li></ul>" in page
    assert "<ol><li>first</li><li>second</li></ol>" in page
    assert "<pre><code>{&quot;raw&quot;: &lt;1&gt;}</code></pre>" in page
    uri = re.search(r'<img src="data:image/png;base64,([^"]+)" alt="the figure">', page)
    assert uri is not None and base64.b64decode(uri.group(1)) == data
    assert '<span class="missing">[missing figure: missing.png]</span>' in page
    assert not re.search(r"(src|href)=\"(https?:)?//", page)  # nothing loaded from elsewhere


def test_optimize_report_on_a_real_graph(shared_data, tmp_path):
    from posekit.apps.optimize import OptimizeSettings, run_optimize

    graph = shared_data("posegraph/csail_pose_graph/csail.g2o")
    summary = run_optimize(OptimizeSettings(), graph=graph, output=tmp_path)
    text = (summary.results / "report.md").read_text()
    metrics = json.loads((summary.results / "metrics.json").read_text())
    assert f"| chi2 final | {format_value(metrics['chi2_final'])} |" in text
    assert abs(metrics["chi2_final"] - 38.956) < 0.01  # the reference optimum of csail
    assert "| solve | " in text and " | s |" in text and "### Metrics: certificate" in text
    assert "![before after](before_after.png)" in text
    assert "{" not in text.split("## Metrics", 1)[1]
    if chromium_path() is not None:  # the real figure decodes in the browser at its size (1320 × 660 px)
        report = load_page(summary.results / "report.html")
        assert [(i["width"], i["height"]) for i in report.images] == [(1320, 660)]
        assert report.console_errors == [] and report.exceptions == [] and report.requests == []


def test_report_html_renders_in_headless_chromium(tmp_path):
    """The page of a real run opens in Chromium with every image decoded and no console error."""
    require_chromium()
    results = open_run(tmp_path, "probe", _Settings())
    for name in ("one.png", "two.png", "deep/three.png"):
        _png(results.file(name), 40, 60)
    finish_run(results, {"rmse_m": 0.1, "timings_s": {"a": 1.0}})
    report = load_page(results.path / "report.html")
    assert report.title.startswith("posekit probe")
    assert len(report.images) == 3
    assert all(i["complete"] and (i["width"], i["height"]) == (60, 40) for i in report.images), report.images
    assert report.console_errors == [] and report.exceptions == [] and report.requests == []


def test_chromium_harness_sees_broken_pages(tmp_path):
    """The check above can fail: a broken image, a console error and a thrown exception are seen."""
    require_chromium()
    page = tmp_path / "bad.html"
    page.write_text("<!DOCTYPE html><html><head><title>bad</title></head><body>"
                    "<img src=\"data:image/png;base64,AAAA\"><script>console.error('boom');"
                    "setTimeout(() => { throw new Error('late'); }, 0); null.x;</script></body></html>")
    report = load_page(page)
    assert report.images[0]["width"] == 0
    assert any("boom" in e for e in report.console_errors)
    assert report.exceptions


def test_missing_chromium_fails_when_ci_requires_it(monkeypatch):
    """With POSEKIT_REQUIRE_CHROMIUM set (``.ci/run``) a missing browser is a failure, not a skip."""
    import chromium_page

    monkeypatch.setattr(chromium_page, "chromium_path", lambda: None)
    monkeypatch.setenv(REQUIRE_VARIABLE, "1")
    with pytest.raises(pytest.fail.Exception, match="POSEKIT_REQUIRE_CHROMIUM is set"):
        require_chromium()
    monkeypatch.setenv(REQUIRE_VARIABLE, "0")
    with pytest.raises(pytest.skip.Exception, match="chromium is absent"):
        require_chromium()


def test_scale_bar_lengths_and_block_reduction():
    from posekit.apps.map_figure import block_min, nice_length

    assert [nice_length(x) for x in (7.3, 0.37, 20.0, 1.0, 0.0)] == [5.0, 0.2, 20.0, 1.0, 0.0]
    image = np.full((5, 7), 200, dtype=np.uint8)
    image[1, 1], image[4, 6] = 0, 10  # a wall cell in the first block, one in the last (padded) block
    reduced = block_min(image, 3)
    assert reduced.shape == (2, 3) and reduced.tolist() == [[0, 200, 200], [200, 200, 10]]


@pytest.mark.slow
def test_slam_report_on_a_real_log_has_tables_and_the_map_figure(shared_data, tmp_path):
    """``slam --truth CORRECTED``: the diagnostic as tables with units (no JSON), map.png a figure
    (not one pixel per cell) and every figure in report.html."""
    import cv2

    from posekit.apps.slam import run_slam

    log = shared_data("laser/intel.clf.bz2")
    ref = shared_data("laser/radish_corrected/intel-corrected.log.gz")
    summary = run_slam(log=log, truth=ref, limit=300, output=tmp_path)
    folder = summary.results
    text = (folder / "report.md").read_text()
    assert "```" not in text and "{" not in text
    e = summary.evaluation
    assert e is not None and 0 < e["trans_mean"] < 0.2
    assert f"| trans mean | {format_value(e['trans_mean'])} | m |" in text
    assert f"| rot mean | {format_value(e['rot_mean_deg'])} | ° |" in text
    assert "### Loop closures against the reference" in text
    pngs = sorted(p.name for p in folder.glob("*.png"))
    assert {"map.png", "trajectory.png"} <= set(pngs)
    assert all(f"]({name})" in text for name in pngs)
    page = (folder / "report.html").read_text()
    assert page.count("<img src=\"data:image/png;base64,") == len(pngs)
    grid = (folder / "map.pgm").read_bytes().split(b"\n", 2)[1].split()
    figure = cv2.imread(str(folder / "map.png"))
    assert figure.shape[1] == 9 * 120 and figure.shape[:2] != (int(grid[1]), int(grid[0]))  # a 9-inch figure


def test_every_job_that_opens_a_results_folder_finishes_it():
    """report.md and report.html come from finish_run: every module that opens a run folder
    (recorded_run / open_run) also finishes it there."""
    import ast

    src = Path(__file__).resolve().parents[2] / "src" / "posekit"
    openers, missing = [], []
    for path in sorted(src.rglob("*.py")):
        if path.name == "run_folder.py":
            continue
        names = {n.func.id if isinstance(n.func, ast.Name) else getattr(n.func, "attr", "")
                 for n in ast.walk(ast.parse(path.read_text(encoding="utf-8"))) if isinstance(n, ast.Call)}
        if names & {"recorded_run", "open_run"}:
            openers.append(path.name)
            if "finish_run" not in names:
                missing.append(str(path.relative_to(src)))
    assert len(openers) >= 17, openers  # slam, odometry, optimize, ..., eval-slam, eval-recognition, sweep
    assert not missing, missing


def test_storey_path_breaks_where_the_flight_left_the_storey():
    from posekit.apps.map_figure import storey_path_xy

    xy = np.arange(12.0).reshape(6, 2)
    path = storey_path_xy(xy, np.array([True, True, False, False, True, False]))
    np.testing.assert_array_equal(path, [[0, 1], [2, 3], [np.nan, np.nan], [8, 9]])
    assert storey_path_xy(xy, np.zeros(6, dtype=bool)).shape == (0, 2)


def test_uav_storey_maps_are_map_figures_with_the_storey_path(tmp_path):
    """fly/demo's ``map_level<k>.png``: the map figure (axes in m, scale bar, the storey's path in blue)."""
    from types import SimpleNamespace

    import matplotlib.image

    from posekit.apps.uav_report import _plot_level_maps
    from posekit.mapping.occupancy_grid import OccupancyGrid, OccupancyGridConfig

    grid = OccupancyGrid(OccupancyGridConfig(resolution=0.05), bounds=(-5.0, -5.0, 5.0, 5.0))
    angles = np.linspace(-np.pi, np.pi, 360, endpoint=False)
    grid.insert_scan(np.zeros(3), np.full(360, 4.0), angles)
    t = np.linspace(0.0, 2 * np.pi, 200)
    positions = np.column_stack([3 * np.cos(t), 3 * np.sin(t), np.zeros_like(t)])
    result = SimpleNamespace(trajectory=SimpleNamespace(positions=positions),
                             diagnostics={"level": np.where(t < 4.0, 0, 1)})
    grids = SimpleNamespace(levels=[SimpleNamespace(grid=grid, index=0, z_floor=0.0)])
    results = open_run(tmp_path, "probe", _Settings())
    assert _plot_level_maps(result, grids, results) == ["map_level0.png"]
    rgb = matplotlib.image.imread(results.path / "map_level0.png")[..., :3]
    blue = rgb[..., 2] - rgb[..., 0] > 0.25  # the path (tab:blue) on a grey map
    assert blue.sum() > 300
    assert rgb.shape[1] == 9 * 120  # MapFigureConfig: 9 in at 120 dpi
