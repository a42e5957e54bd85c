"""``posekit optimize GRAPH``: optimise a pose graph (g2o or iSAM text)."""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

from posekit.cli.common import add_subcommand, console, progress_bar
from posekit.util.figures import save_figure

log = logging.getLogger(__name__)

EXAMPLES = """\
  posekit optimize M3500.g2o -o M3500_opt.g2o
  posekit optimize torus3D.g2o -o torus_opt.g2o              # global start + optimality certificate
  posekit optimize cubicle.g2o --information isotropic -o cubicle_opt.g2o
  posekit optimize sphere2500.g2o --init file --method lm --no-certify -o sphere_opt.g2o
  posekit optimize kitti_00_alpha_0.00.g2o --robust switchable --robust-scale 1e4 --incremental -o out.g2o
  posekit optimize city10000.g2o --init lago --plot before_after.png -o city_opt.g2o
"""


def register(subparsers) -> None:
    parser = add_subcommand(
        subparsers, "optimize", help="optimise a pose graph (g2o / iSAM)",
        description="Optimise the poses of GRAPH (SE(2) or SE(3)) with sparse Gauss-Newton, "
                    "Levenberg-Marquardt or dog-leg from the better of the file's poses and a global "
                    "initialisation (LAGO in 2D, chordal in 3D), optionally with a robust treatment of loop "
                    "closures; then certify global optimality (SE-Sync's dual certificate of the isotropic "
                    "problem) and, when it fails, restart from the global initialisation and keep the better. "
                    "Writes OUT.g2o, OUT.json (costs, certificate) and a before/after plot.",
        examples=EXAMPLES,
    )
    parser.add_argument("graph", type=Path, metavar="GRAPH")
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="OUT.g2o")
    parser.add_argument("--method", choices=("gn", "lm", "dogleg"), default="gn")
    parser.add_argument("--init", choices=("auto", "file", "odometry", "lago", "chordal"), default="auto",
                        help="initial poses: auto (default: the file's poses or the global initialisation, whichever "
                             "costs less; with --robust the robust seeding), as read, odometry chaining, or global "
                             "(lago 2D / chordal 3D)")
    parser.add_argument("--information", choices=("nearest-pd", "isotropic", "strict"), default="nearest-pd",
                        help="g2o information blocks that are not positive definite: repair to the nearest "
                             "positive-definite one with a warning (default), use SE-Sync's isotropic weights for "
                             "every edge, or refuse the file (strict)")
    parser.add_argument("--no-certify", dest="certify", action="store_false",
                        help="skip the global-optimality certificate (and the restart when it fails)")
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
    parser.add_argument("--no-plot", dest="draw", action="store_false", help="write no plot")
    parser.add_argument("--from", dest="fmt", choices=("g2o", "isam"), default=None)
    parser.set_defaults(func=run)


def _read(path: Path, fmt: str | None, information: str = "nearest-pd"):
    from posekit.io.registry import detect, get_format

    spec = get_format(fmt) if fmt else detect(path, kind="posegraph")
    if spec.name == "g2o":
        return spec.readers["posegraph"](path, information=information)
    return spec.readers["posegraph"](path)


def run(args: argparse.Namespace) -> int:
    import time

    import numpy as np
    from rich.table import Table

    from posekit.errors import DataError
    from posekit.graph.certificate import certify_or_restart
    from posekit.graph.incremental import replay_incremental
    from posekit.graph.init_chain import chain_initialize
    from posekit.graph.init_global import choose_start, global_initialize
    from posekit.graph.metrics import sesync_objective
    from posekit.graph.robust import RobustOptions, robust_optimize
    from posekit.graph.solver import SolverOptions
    from posekit.io.g2o import write_g2o
    from posekit.results import to_jsonable
    from posekit.util.atomic import atomic_write_text

    t0 = time.perf_counter()
    graph = _read(args.graph, args.fmt, args.information)
    graph.check_connected(str(args.graph))
    before = graph.poses.copy()
    solver = SolverOptions(method=args.method, max_iterations=args.max_iterations, se3_residual=args.se3_residual)
    t_init = time.perf_counter()
    init_used = args.init
    global_poses = None
    if args.init == "odometry":
        # with a robust back-end, chain the odometry only: false closures must not shape the start
        base = graph.subset_edges(~graph.is_loop) if args.robust != "none" else graph
        graph = graph.with_poses(chain_initialize(base))
    elif args.init in ("lago", "chordal"):
        if (args.init == "lago") != (graph.dim == 2):
            raise DataError(f"--init {args.init} is for {'2D' if args.init == 'lago' else '3D'} graphs; "
                            f"{args.graph} is {graph.dim}D (use --init {'chordal' if graph.dim == 3 else 'lago'} or auto)")
        global_poses = global_initialize(graph)
        graph = graph.with_poses(global_poses)
    elif args.init == "auto" and args.robust == "none":
        # a global start wherever it costs less than the file's poses (false closures cannot mislead
        # it here: without --robust every edge is trusted anyway)
        choice = choose_start(graph, se3_residual=args.se3_residual)
        global_poses = choice.global_poses
        low, high = sorted((choice.file_chi2, choice.global_chi2))
        init_used = f"auto: {'global' if choice.is_global else 'file'} (chi2 {low:.6g} vs {high:.6g})"
        graph = graph.with_poses(choice.poses)
    elif args.init == "auto":
        init_used = "auto: robust seeding"
    t_init = time.perf_counter() - t_init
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
    solve_s = out.time_s
    cert = None
    has_priors = len(graph.prior_nodes) > 0
    cert_note = ("skipped (--no-certify)" if not args.certify else
                 "skipped (robust back-end: closures may be wrong)" if args.robust != "none" else
                 "skipped (the graph has priors, which SE-Sync's problem does not)")
    if args.certify and args.robust == "none" and not has_priors:
        cert, restarted = certify_or_restart(graph, res, solver, global_poses)
        if restarted is not None:
            res = restarted
        cert_note = cert.line() + " of SE-Sync's isotropic problem" + \
            ("; restarted from the global initialisation" if restarted is not None else "")
    write_g2o(res.graph, args.output)
    plot = None
    if args.draw:
        plot = args.plot or args.output.with_suffix(".png")
        _plot(before, res.graph.poses, graph, out.accepted, plot)
    summary = {"graph": str(args.graph), "poses": graph.num_nodes, "edges": graph.num_edges,
               "loop_closures": int(graph.is_loop.sum()), "initialisation": init_used, "method": args.method,
               "robust": args.robust, "information": args.information, "chi2_initial": res.chi2_initial,
               "chi2_final": res.chi2_final, "sesync_objective": sesync_objective(res.graph),
               "iterations": res.iterations, "converged": bool(res.converged), "reason": res.reason,
               "solve_s": solve_s, "total_s": time.perf_counter() - t0,
               "certificate": None if cert is None else {
                   "certified": cert.certified, "epsilon": cert.epsilon, "lambda_min": cert.lambda_min,
                   "sesync_objective": cert.objective, "stationarity": cert.stationarity, "seconds": cert.seconds}}
    atomic_write_text(args.output.with_suffix(".json"), json.dumps(to_jsonable(summary), indent=2) + "\n")
    if not args.quiet:
        loops = graph.is_loop
        table = Table(title=f"posekit optimize {args.graph.name}")
        table.add_column("quantity", style="bold")
        table.add_column("value")
        rows = [("poses / edges / loop closures", f"{graph.num_nodes} / {graph.num_edges} / {int(loops.sum())}"),
                ("initialisation", f"{init_used} ({t_init:.3f} s)"),
                ("method / robust", f"{args.method} / {args.robust}"),
                ("chi2 before (g2o convention)", f"{res.chi2_initial:.6g}"),
                ("chi2 after", f"{res.chi2_final:.6g}"),
                ("chi2 after, accepted edges", f"{out.chi2_inliers:.6g}"),
                ("SE-Sync objective after", f"{sesync_objective(res.graph):.6g}"),
                ("global optimum", cert_note + (f" ({cert.seconds:.3f} s)" if cert is not None else "")),
                ("iterations", f"{out.inner_iterations}" + (f" ({out.outer_iterations} GNC steps)" if out.outer_iterations else "")),
                ("converged", f"{res.converged} ({res.reason})"),
                ("rejected loop closures", f"{int(np.sum(loops & ~out.accepted))} of {int(loops.sum())}"),
                ("time", f"{time.perf_counter() - t0:.3f} s (solve {solve_s:.3f} s)"),
                ("output", f"{args.output}, {args.output.with_suffix('.json')}" + (f", {plot}" if plot else ""))]
        for key, value in rows:
            table.add_row(key, value)
        console().print(table)
    return 0


def _plot(before, after, graph, accepted, path: Path) -> None:
    """Before/after plan view: one ``LineCollection`` per kind of edge (loop closures, rejected ones)
    and one line for the odometry path -- a few artists however many edges (city10000: 21,378)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.collections import LineCollection

    d = graph.dim
    fig, axes = plt.subplots(1, 2, figsize=(12, 6))
    for ax, poses, title in ((axes[0], before, "before"), (axes[1], after, "after")):
        xy = poses[:, :2, d]
        loops = graph.edges[graph.is_loop & (accepted if title == "after" else True)]
        rejected = graph.edges[graph.is_loop & ~accepted]
        for edges, colour in ((loops, "tab:green"), (rejected if title == "after" else rejected[:0], "tab:red")):
            if len(edges):
                ax.add_collection(LineCollection(np.stack([xy[edges[:, 0]], xy[edges[:, 1]]], axis=1),
                                                 colors=colour, linewidths=0.3, alpha=0.5))
        ax.plot(xy[:, 0], xy[:, 1], color="tab:blue", lw=0.6)
        ax.set_title(f"{title} ({'green: loop closures, red: rejected' if title == 'after' else 'green: loop closures'})")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
