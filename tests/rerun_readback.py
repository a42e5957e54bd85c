"""Read a ``.rrd`` back with rerun's own reader (``rerun.chunk.RrdReader``, rerun-sdk 0.47) for the tests
of the viewer: per entity path, the temporal rows and the static components."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np


@dataclass
class Entity:
    """What one entity path holds in a recording: ``rows`` temporal rows (one per time-line step)
    with their ``frames`` (the ``frame`` line) and ``columns`` (component name -> list of rows),
    and ``static`` (component name -> its one value)."""

    rows: int = 0
    frames: list[int] = field(default_factory=list)
    columns: dict[str, list[Any]] = field(default_factory=dict)
    static: dict[str, Any] = field(default_factory=dict)


def read_rrd(path: str | Path) -> dict[str, Entity]:
    """Entity path (without the leading ``/``) -> :class:`Entity`, from the first recording of ``path``."""
    from rerun.chunk import RrdReader

    out: dict[str, Entity] = {}
    for chunk in RrdReader(path).stream():
        entity = out.setdefault(chunk.entity_path.lstrip("/"), Entity())
        batch = chunk.to_record_batch()
        names = [n for n in batch.schema.names if ":" in n]
        if chunk.is_static:
            for name in names:
                entity.static[name] = batch.column(name).to_pylist()[-1]
            continue
        entity.rows += chunk.num_rows
        if "frame" in batch.schema.names:
            entity.frames += batch.column("frame").to_pylist()
        for name in names:
            entity.columns.setdefault(name, []).extend(batch.column(name).to_pylist())
    return out


def positions(value: Any) -> np.ndarray:
    """A ``Points3D:positions`` / ``Transform3D:translation`` value as an ``(N, 3)`` array."""
    return np.asarray(value, dtype=np.float64).reshape(-1, 3)
