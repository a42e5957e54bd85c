"""Shared test fixtures: the real data folder and helpers; the tiers as markers.

The tests come in three tiers, one folder each, marked by folder so that ``pytest -m unit`` (and
``real_data``, ``cli``) selects one:

- ``tests/unit``: one module's behaviour: known answers, round trips, properties, simulated data,
  and its checks on a small real file where one exists (those skip without ../shared);
- ``tests/real_data``: modules whose tests are mostly error bounds and reference values on the
  recordings in ../shared/data (each skips with the reason when the file is absent);
- ``tests/cli``: the commands end to end on small inputs, the batch commands, and the grammar
  of the command line (a domain's own command test may sit with its domain's tests).

Tests that take more than ~5 s are also marked ``slow``: ``pytest -m "not slow"`` is the quick loop.
"""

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


TIERS = ("unit", "real_data", "cli")


def pytest_collection_modifyitems(config, items):
    """Mark every test with its tier (the folder it lives in)."""
    here = Path(__file__).resolve().parent
    for item in items:
        try:
            tier = Path(str(item.fspath)).resolve().relative_to(here).parts[0]
        except ValueError:  # a test outside tests/
            continue
        if tier in TIERS:
            item.add_marker(getattr(pytest.mark, tier))
