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


def intel_scan_points(n: int) -> list[np.ndarray]:
    """Points (N, 2) of the first ``n`` FLASER scans of intel.clf.bz2 (skips without the data)."""
    from posekit.io.carmen import stream_carmen
    from posekit.types.laserlog import ScanRecord

    scans = []
    for rec in stream_carmen(data_path("laser/intel.clf.bz2")):
        if isinstance(rec, ScanRecord):
            scans.append(rec.scan.points())
            if len(scans) >= n:
                break
    return scans


def intel_prefix_inputs(n_scans: int):
    """Odometry inputs of the first ``n_scans`` scans of intel.clf.bz2 (read only that far)."""
    from posekit.io.carmen import stream_carmen
    from posekit.odometry import odometry_inputs
    from posekit.types.laserlog import LaserLog, ScanRecord

    raw_path = data_path("laser/intel.clf.bz2")
    records, scans = [], 0
    for rec in stream_carmen(raw_path):
        records.append(rec)
        scans += isinstance(rec, ScanRecord)
        if scans >= n_scans:
            break
    return odometry_inputs(LaserLog.from_records(records, source=str(raw_path)))


def intel_prefix(n_scans: int):
    """Odometry inputs of the first ``n_scans`` scans of intel.clf.bz2 and the reference relations
    from its GMapping-corrected log (20 s window): ``(inputs, reference)``."""
    from posekit.io.carmen import read_carmen
    from posekit.slam.evaluate import reference_from_corrected

    inputs = intel_prefix_inputs(n_scans)
    corrected = read_carmen(data_path("laser/radish_corrected/intel-corrected.log.gz"))
    return inputs, reference_from_corrected(inputs.scans, inputs.times, corrected, window=20.0)
