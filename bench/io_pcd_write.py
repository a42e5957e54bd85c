"""PCD writing: time and peak memory of the LZF compressor (issue 22), posekit vs python-lzf.

Run: ``cd /work/main && OMP_NUM_THREADS=1 .venv/bin/python -m bench.io_pcd_write``

Cases (real PCL data): ``milk_cartoon_all_small_clorox.pcd`` (640×480 organized, x y z rgb,
3.7 MB of point data) as it is, and tiled 10× (3.07 M points, 37 MB) to show that time grows
linearly and memory stays bounded (the compressor works in 1 MiB segments).

Implementations:

- ``posekit binary_compressed`` -- :func:`posekit.io.pcd_write.write_pcd` with the numba-compiled
  LZF compressor (what a core install runs; numba is a core dependency);
- ``posekit binary`` -- uncompressed binary, what ``posekit convert X Y.pcd`` writes;
- ``... pure-Python reference LZF`` -- the segmented pure-Python encoder (numba missing or broken),
  on the 307 k-point case only;
- ``python-lzf binary_compressed`` -- the same writer with the C binding (``pcd`` extra), when installed.

Columns: wall ``median_s``, ``cpu_s`` (process time, less disturbed by a loaded machine),
``peak_MiB`` (tracemalloc: Python and numpy allocations), ``file_MiB``.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from bench.harness import BenchTable, data_file, optional_peer, peak_memory, time_call
from posekit.io import lzf
from posekit.io.pcd import read_pcd, write_pcd
from posekit.types.cloud import PointCloud

SCENE = "clouds/pcl_test/milk_cartoon_all_small_clorox.pcd"


def _tiled(cloud: PointCloud, times: int) -> PointCloud:
    return PointCloud(xyz=np.tile(cloud.xyz, (times, 1)),
                      colors=None if cloud.colors is None else np.tile(cloud.colors, (times, 1)))


def _cpu(fn) -> float:
    start = time.process_time()
    fn()
    return time.process_time() - start


def main() -> None:
    peer = optional_peer("lzf")
    table = BenchTable("io_pcd_write", description="PCD writing (seconds, MiB), posekit LZF vs python-lzf")
    scene = read_pcd(data_file(SCENE))
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out.pcd"
        for case, cloud in (("scene 640x480 (307 k points)", scene), ("scene tiled 10x (3.07 M points)",
                                                                       _tiled(scene, 10))):
            runs = [("posekit binary_compressed", "binary_compressed", "numpy"),
                    ("posekit binary", "binary", "numpy")]
            if len(cloud) < 1_000_000:  # the reference takes ~4 s a MiB
                runs.append(("posekit binary_compressed, pure-Python reference LZF", "binary_compressed", "python"))
            if peer is not None:
                runs.append(("python-lzf binary_compressed", "binary_compressed", "auto"))
            for impl, encoding, mode in runs:
                previous = lzf.set_decoder(mode)
                try:
                    def write(c=cloud, e=encoding) -> None:
                        write_pcd(c, out, encoding=e)

                    timing = time_call(write, repeat=3, warmup=1, max_seconds=30)
                    table.add(case, impl, timing, cpu_s=round(_cpu(write), 3),
                              peak_MiB=round(peak_memory(write), 1),
                              file_MiB=round(out.stat().st_size / 2**20, 2), points=len(cloud))
                finally:
                    lzf.set_decoder(previous)
    table.finish()


if __name__ == "__main__":
    main()
