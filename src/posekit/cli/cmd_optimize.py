"""``posekit optimize GRAPH``: optimise a pose graph (g2o or iSAM text); the job is
:func:`posekit.apps.optimize.run_optimize`."""

from __future__ import annotations

import argparse
from pathlib import Path

from posekit.cli.common import (
    add_from_argument,
    add_output_argument,
    add_plot_argument,
    add_rerun_arguments,
    add_settings_arguments,
    add_subcommand,
    add_write_argument,
    bars,
    console,
    load_settings,
    positive_float,
    positive_int,
    show_in_rerun,
)

EXAMPLES = """\
  posekit optimize M3500.g2o --write M3500_opt.g2o
  posekit optimize torus3D.g2o                               # global start + optimality certificate
  posekit optimize cubicle.g2o --information isotropic
  posekit optimize sphere2500.g2o --init file --method lm --no-certify
  posekit optimize kitti_00_alpha_0.00.g2o --robust switchable --robust-scale 1e4 --incremental
  posekit optimize city10000.g2o --init lago --no-plot -o runs
The run folder DIR/optimize/<time>/ holds graph.g2o (optimised), metrics.json (costs, certificate),
config.yml and before_after.png.
"""


def register(subparsers) -> None:
    parser = add_subcommand(
        subparsers, "optimize", help="optimise a pose graph (g2o / iSAM)",
        description="Optimise the poses of GRAPH (SE(2) or SE(3)) with sparse Gauss-Newton, "
                    "Levenberg-Marquardt or dog-leg from the better of the file's poses and a global "
                    "initialisation (LAGO in 2D, chordal in 3D), optionally with a robust treatment of loop "
                    "closures; then certify global optimality (SE-Sync's dual certificate of the isotropic "
                    "problem: SE-Sync's F proven within 1e-4 of its global optimum) and, when it fails, restart "
                    "from the global initialisation and climb SE-Sync's Riemannian staircase, keeping the best.",
        examples=EXAMPLES,
    )
    parser.add_argument("graph", type=Path, metavar="GRAPH", help="pose graph file (g2o SE2/SE3 or iSAM text)")
    add_output_argument(parser)
    add_write_argument(parser, what="the optimised graph (g2o)")
    parser.add_argument("--method", choices=("gn", "lm", "dogleg"), default=None,
                        help="solver step policy: Gauss-Newton (default), Levenberg-Marquardt, dog-leg")
    parser.add_argument("--init", choices=("auto", "file", "odometry", "lago", "chordal"), default=None,
                        help="initial poses: auto (default: the file's poses or the global initialisation, whichever "
                             "costs less; with --robust the robust seeding), as read, odometry chaining, or global "
                             "(lago 2D / chordal 3D)")
    parser.add_argument("--information", choices=("nearest_pd", "isotropic", "strict"), default=None,
                        help="g2o information blocks that are not positive definite: repair to the nearest "
                             "positive-definite one with a warning (default nearest_pd), use SE-Sync's isotropic "
                             "weights for every edge, or refuse the file (strict)")
    parser.add_argument("--no-certify", dest="certify", action="store_const", const=False, default=None,
                        help="skip the global-optimality certificate (and the restart and staircase when it fails)")
    parser.add_argument("--robust", choices=("none", "huber", "cauchy", "dcs", "switchable", "max_mixture", "gnc"),
                        default=None, help="robust treatment of loop closures (default none)")
    parser.add_argument("--robust-scale", type=positive_float, default=None,
                        help="kernel scale on the squared error chi2 (dcs phi, switch prior, GNC threshold)")
    parser.add_argument("--incremental", action="store_const", const=True, default=None,
                        help="with --robust: feed the graph in online order, 100 nodes at a time")
    parser.add_argument("--se3-residual", choices=("geodesic", "g2o", "boxminus"), default=None,
                        help="SE(3) edge residual (default geodesic)")
    parser.add_argument("--max-iterations", type=positive_int, default=None, metavar="N",
                        help="solver iteration limit (default 100)")
    add_plot_argument(parser, what="before_after.png")
    add_from_argument(parser, what="GRAPH")
    add_settings_arguments(parser, set_example="method=lm")
    parser.set_defaults(func=run)
    add_rerun_arguments(parser)


def _settings(args: argparse.Namespace, settings_class: type):
    dotted = {name: getattr(args, name) for name in ("method", "init", "information", "certify", "robust",
                                                     "robust_scale", "incremental", "se3_residual",
                                                     "max_iterations")}
    return load_settings(settings_class, args, dotted)


def run(args: argparse.Namespace) -> int:
    from posekit.apps import optimize as app

    settings = _settings(args, app.OptimizeSettings)
    s = app.run_optimize(settings, graph=args.graph, fmt=args.fmt, output=args.output, write=args.write,
                         plot=args.plot, bars=bars(args))
    if not args.quiet:
        console().print(_table(args.graph.name, s, settings))
    show_in_rerun(args, s.results)
    return 0


def _table(name: str, s, settings):
    from rich.table import Table

    m = s.metrics
    table = Table(title=f"posekit optimize {name}")
    table.add_column("quantity", style="bold")
    table.add_column("value")
    outer = f" ({m['outer_iterations']} GNC steps)" if m["outer_iterations"] else ""
    cert_s = f" ({m['certificate_s']:.3f} s with the polish)" if s.certificate is not None else ""
    rows = [("poses / edges / loop closures", f"{m['poses']} / {m['edges']} / {m['loop_closures']}"),
            ("initialisation", f"{m['initialisation']} ({m['init_s']:.3f} s)"),
            ("method / robust", f"{settings.method} / {settings.robust}"),
            ("chi2 before (g2o convention)", f"{m['chi2_initial']:.6g}"),
            ("chi2 after", f"{m['chi2_final']:.6g}"),
            ("chi2 after, accepted edges", f"{m['chi2_inliers']:.6g}"),
            ("SE-Sync objective after", f"{m['sesync_objective']:.6g}"),
            ("global optimum", s.certificate_note + cert_s),
            ("iterations", f"{m['inner_iterations']}{outer}"),
            ("converged", f"{m['converged']} ({m['reason']})"),
            ("rejected loop closures", f"{m['rejected_loop_closures']} of {m['loop_closures']}"),
            ("time", f"{m['total_s']:.3f} s (solve {m['solve_s']:.3f} s)"),
            ("results", str(s.results))]
    for key, value in rows:
        table.add_row(key, value)
    return table
