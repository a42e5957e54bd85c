"""``posekit optimize GRAPH``: optimise a pose graph (g2o or iSAM text)."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from posekit.cli.common import add_subcommand, console, progress_bar
from posekit.util.figures import save_figure

log = logging.getLogger(__name__)

EXAMPLES = """\
  posekit optimize M3500.g2o -o M3500_opt.g2o
  posekit optimize sphere2500.g2o --init chordal --method lm -o sphere_opt.g2o
  posekit optimize kitti_00_alpha_0.00.g2o --robust switchable --robust-scale 1e4 --incremental -o out.g2o
  posekit optimize city10000.g2o --init lago --plot before_after.png -o city_opt.g2o
"""


def register(subparsers) -> None:
    parser = add_subcommand(
        subparsers, "optimize", help="optimise a pose graph (g2o / iSAM)",
        description="Optimise the poses of GRAPH (SE(2) or SE(3)) with sparse Gauss-Newton, "
                    "Levenberg-Marquardt or dog-leg, optionally with a global initialisation and a "
                    "robust treatment of loop closures; write OUT.g2o, print a summary and save a "
                    "before/after plot.",
        examples=EXAMPLES,
    )
    parser.add_argument("graph", type=Path, metavar="GRAPH")
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="OUT.g2o")
    parser.add_argument("--method", choices=("gn", "lm", "dogleg"), default="gn")
    parser.add_argument("--init", choices=("file", "odometry", "lago", "chordal"), default="file",
                        help="initial poses: as read, odometry chaining, or global (lago 2D / chordal 3D)")
    parser.add_argument("--robust", choices=("none", "huber", "cauchy", "dcs", "switchable", "max-mixture", "gnc"),
                        default="none", help="robust treatment of loop closures")
    parser.add_argument("--robust-scale", type=float, default=None,
                        help="kernel scale on the squared error chi2 (dcs phi, switch prior, GNC threshold)")
    parser.add_argument("--incremental", action="store_true",
                        help="with --robust: feed the graph in online order, 100 nodes at a time")
    parser.add_argument("--se3-residual", choices=("geodesic", "g2o", "boxminus"), default="geodesic")
    parser.add_argument("--max-iterations", type=int, default=100)
    parser.add_argument("--plot", type=Path, default=None, metavar="PNG",
                        help="before/after plot (default: OUT with .png)")
    parser.add_argument("--from", dest="fmt", choices=("g2o", "isam"), default=None)
    parser.set_defaults(func=run)


def _read(path: Path, fmt: str | None):
    from posekit.io.registry import detect, get_format

    spec = get_format(fmt) if fmt else detect(path, kind="posegraph")
    return spec.readers["posegraph"](path)


def run(args: argparse.Namespace) -> int:
    import time

    import numpy as np
    from rich.table import Table

    from posekit.graph.incremental import replay_incremental
    from posekit.graph.init_chain import chain_initialize
    from posekit.graph.metrics import sesync_objective
    from posekit.graph.robust import RobustOptions, robust_optimize
    from posekit.graph.solver import SolverOptions
    from posekit.io.g2o import write_g2o

    t0 = time.perf_counter()
    graph = _read(args.graph, args.fmt)
    graph.check_connected(str(args.graph))
    before = graph.poses.copy()
    t_init = time.perf_counter()
    if args.init == "odometry":
        # with a robust back-end, chain the odometry only: false closures must not shape the start
        base = graph.subset_edges(~graph.is_loop) if args.robust != "none" else graph
        graph = graph.with_poses(chain_initialize(base))
    elif args.init == "lago":
        from posekit.graph.init_lago import lago_initialize

        graph = graph.with_poses(lago_initialize(graph))
    elif args.init == "chordal":
        from posekit.graph.init_chordal import chordal_initialize

        graph = graph.with_poses(chordal_initialize(graph))
    t_init = time.perf_counter() - t_init
    solver = SolverOptions(method=args.method, max_iterations=args.max_iterations, se3_residual=args.se3_residual)
    kwargs = {}
    if args.robust_scale is not None:
        kwargs = {"dcs_phi": args.robust_scale, "switch_prior": args.robust_scale, "gnc_c2": args.robust_scale}
    ropts = RobustOptions(method=args.robust, solver=solver, **kwargs)
    with progress_bar(args, f"optimising {args.graph.name}") as bar:
        if args.incremental and args.robust != "none":
            out = replay_incremental(graph, robust=ropts, progress=bar)
        else:
            out = robust_optimize(graph, ropts, progress=bar)
    res = out.result
    write_g2o(res.graph, args.output)
    plot = args.plot or args.output.with_suffix(".png")
    _plot(before, res.graph.poses, graph, out.accepted, plot)
    if not args.quiet:
        loops = graph.is_loop
        table = Table(title=f"posekit optimize {args.graph.name}")
        table.add_column("quantity", style="bold")
        table.add_column("value")
        rows = [("poses / edges / loop closures", f"{graph.num_nodes} / {graph.num_edges} / {int(loops.sum())}"),
                ("initialisation", f"{args.init} ({t_init:.3f} s)"),
                ("method / robust", f"{args.method} / {args.robust}"),
                ("chi2 before (g2o convention)", f"{res.chi2_initial:.6g}"),
                ("chi2 after", f"{res.chi2_final:.6g}"),
                ("chi2 after, accepted edges", f"{out.chi2_inliers:.6g}"),
                ("SE-Sync objective after", f"{sesync_objective(res.graph):.6g}"),
                ("iterations", f"{out.inner_iterations}" + (f" ({out.outer_iterations} GNC steps)" if out.outer_iterations else "")),
                ("converged", f"{res.converged} ({res.reason})"),
                ("rejected loop closures", f"{int(np.sum(loops & ~out.accepted))} of {int(loops.sum())}"),
                ("time", f"{time.perf_counter() - t0:.3f} s (solve {out.time_s:.3f} s)"),
                ("output", f"{args.output}, {plot}")]
        for key, value in rows:
            table.add_row(key, value)
        console().print(table)
    return 0


def _plot(before, after, graph, accepted, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    d = graph.dim
    fig, axes = plt.subplots(1, 2, figsize=(12, 6))
    for ax, poses, title in ((axes[0], before, "before"), (axes[1], after, "after")):
        xy = poses[:, :2, d]
        loops = graph.edges[graph.is_loop & (accepted if title == "after" else True)]
        rejected = graph.edges[graph.is_loop & ~accepted]
        if len(loops):
            seg = np.stack([xy[loops[:, 0]], xy[loops[:, 1]]], axis=1)
            ax.plot(seg[:, :, 0].T, seg[:, :, 1].T, color="tab:green", lw=0.3, alpha=0.5)
        if len(rejected) and title == "after":
            seg = np.stack([xy[rejected[:, 0]], xy[rejected[:, 1]]], axis=1)
            ax.plot(seg[:, :, 0].T, seg[:, :, 1].T, color="tab:red", lw=0.3, alpha=0.5)
        ax.plot(xy[:, 0], xy[:, 1], color="tab:blue", lw=0.6)
        ax.set_title(f"{title} ({'green: loop closures, red: rejected' if title == 'after' else 'green: loop closures'})")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
