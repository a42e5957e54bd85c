"""The floor-plan grid cache: keyed by the grid settings, written atomically, read back."""

from __future__ import annotations

import numpy as np

from posekit.apps import plan_worlds
from posekit.apps.plan_worlds import PlanGridConfig


def test_grid_cache_is_keyed_by_the_grid_settings(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    log = tmp_path / "tiny.log"
    log.write_text("# no scans\n")
    rendered: list[PlanGridConfig] = []

    def fake_render(path, grid_config):
        rendered.append(grid_config)
        return np.full((2, 3), grid_config.resolution, dtype=np.float32), np.zeros(2), np.zeros((1, 2))

    monkeypatch.setattr(plan_worlds, "_render", fake_render)
    coarse = PlanGridConfig(resolution=0.1)
    prob, _, _, cached = plan_worlds._cached_grid(log, PlanGridConfig())
    assert not cached and prob[0, 0] == np.float32(0.05)
    prob, _, _, cached = plan_worlds._cached_grid(log, PlanGridConfig())
    assert cached and prob[0, 0] == np.float32(0.05)
    prob, _, _, cached = plan_worlds._cached_grid(log, coarse)
    assert not cached and prob[0, 0] == np.float32(0.1)
    assert rendered == [PlanGridConfig(), coarse]
    files = sorted(p.name for p in (tmp_path / "cache" / "posekit" / "floor_plans").iterdir())
    assert len(files) == 2 and all(f.endswith(".npz") and f.startswith("tiny.log-") for f in files)
