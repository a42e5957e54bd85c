"""Work functions for the executor tests, imported by name in worker processes (local pool and
Ray), exactly like posekit's own batch tasks."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from posekit.errors import DataError


def moments(seed: int, n: int = 2000) -> dict:
    """A deterministic numerical result: eigen-decomposition of a seeded random covariance."""
    x = np.random.default_rng(seed).normal(size=(n, 4))
    w, v = np.linalg.eigh(x.T @ x / n)
    return {"seed": seed, "eigenvalues": w, "first_vector": np.abs(v[:, -1]), "pid": os.getpid()}


def fail_until(marker_dir: str, key: str, failures: int) -> dict:
    """Raise RuntimeError on the first ``failures`` calls for ``key`` (counted in files), then succeed."""
    d = Path(marker_dir)
    d.mkdir(parents=True, exist_ok=True)
    n = len(list(d.glob(f"{key}.*")))
    (d / f"{key}.{n}").write_text("x")
    if n < failures:
        raise RuntimeError(f"transient failure {n + 1} of {key}")
    return {"calls": n + 1}


def bad_input(path: str) -> dict:
    """Fail like a task given a missing file (an input error: not retried)."""
    raise DataError(f"{path}: model file not found")


def hold_once(marker_dir: str, seed: int, seconds: float = 60.0) -> dict:
    """First call: write this process's pid to ``marker_dir/pid`` and sleep (the test kills the
    worker); later calls: return :func:`moments` at once."""
    d = Path(marker_dir)
    d.mkdir(parents=True, exist_ok=True)
    if not (d / "held").exists():
        (d / "held").write_text("1")
        tmp = d / "pid.tmp"
        tmp.write_text(str(os.getpid()))
        tmp.replace(d / "pid")
        time.sleep(seconds)
    return moments(seed)
