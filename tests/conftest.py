"""Shared test fixtures: the real data folder and helpers."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("POSEKIT_DATA", ROOT.parent / "shared" / "data"))


def data_path(relative: str) -> Path:
    """Path of a file in ../shared/data, skipping the test with a reason when it is absent."""
    path = DATA / relative
    if not path.exists():
        pytest.skip(f"real data file {path} is absent (../shared/data is not beside this checkout)")
    return path


@pytest.fixture
def shared_data():
    """The ``data_path`` helper as a fixture."""
    return data_path


@pytest.fixture
def rng():
    return np.random.default_rng(0)


@pytest.fixture(scope="session")
def ray_cluster():
    """A real local Ray cluster with 2 CPUs for the whole session (skips without the [ray] extra).

    Workers get this folder on PYTHONPATH so that they import the test task functions by name,
    as they import posekit's own.
    """
    ray = pytest.importorskip("ray", reason="the Ray executor needs the [ray] extra")
    from posekit.batch.executor import THREAD_ENV

    here = str(Path(__file__).resolve().parent)
    path = os.pathsep.join(p for p in (here, os.environ.get("PYTHONPATH", "")) if p)
    if not ray.is_initialized():
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
                 runtime_env={"env_vars": {"PYTHONPATH": path, **THREAD_ENV}})
    yield ray
    ray.shutdown()
