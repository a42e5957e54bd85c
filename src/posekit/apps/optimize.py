"""The ``posekit optimize`` job: a pose graph from a global start to a certified optimum.

Reads the graph (g2o or iSAM text), chooses the start (the file's poses or LAGO / chordal,
whichever costs less), solves (GN, LM or dog-leg; a robust back-end when asked), checks global
optimality with SE-Sync's dual certificate (when it fails: a restart from the global start and
the Riemannian staircase of :mod:`posekit.graph.staircase`, the lowest cost kept), and
writes the run folder: ``graph.g2o`` (the optimised graph), ``metrics.json`` (costs, the
certificate), ``config.yml`` and ``before_after.png``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import numpy as np

from posekit.apps.optimize_plot import plot_before_after  # imports matplotlib only when it draws
from posekit.apps.run_folder import ProgressFactory, finish_run, no_progress, recorded_run
from posekit.errors import ConfigError, DataError, FormatError
from posekit.graph.certificate import Certificate
from posekit.graph.incremental import replay_incremental
from posekit.graph.init_chain import chain_initialize, fill_missing_poses
from posekit.graph.init_global import choose_start, global_initialize
from posekit.graph.metrics import sesync_objective
from posekit.graph.robust import RobustMethod, RobustOptions, RobustResult, robust_optimize
from posekit.graph.solver import SolverOptions
from posekit.graph.staircase import CertificateOptions, certify_or_restart
from posekit.io.g2o import write_g2o
from posekit.io.registry import detect, get_format
from posekit.types.posegraph import PoseGraph

__all__ = ["OptimizeSettings", "OptimizeSummary", "read_pose_graph", "run_optimize"]



@dataclass(frozen=True, kw_only=True)
class OptimizeSettings:
    """Settings of ``posekit optimize`` (its ``config.yml``).

    Attributes
    ----------
    method
        Step policy of the sparse solver: Gauss-Newton, Levenberg-Marquardt or dog-leg.
    init
        Start: ``auto`` (the file's poses or the global initialisation, whichever costs less; with a
        robust back-end its own seeding), ``file``, ``odometry`` chaining, ``lago`` (2D), ``chordal`` (3D).
    information
        g2o information blocks that are not positive definite: ``nearest_pd`` repairs them (with a
        warning), ``isotropic`` uses SE-Sync's isotropic weights for every edge, ``strict`` refuses.
    certify
        Check global optimality (SE-Sync's certificate, proving F within ``certificate.rel_gap``
        (1e-4) of its optimum) and, when it fails, restart from the global start and climb the
        Riemannian staircase.
    certificate
        Tuning of that check (:class:`~posekit.graph.staircase.CertificateOptions`): ``rel_gap``,
        the polishing steps and ``staircase`` (``max_rank_steps``, ``rel_gap``, trust-region ...),
        e.g. ``--set certificate.staircase.max_rank_steps=5``.
    robust, robust_scale, incremental
        Robust treatment of loop closures, its kernel scale on chi2 (DCS phi, switch prior, GNC
        threshold; ``None``: each method's default), and online order 100 nodes at a time.
    se3_residual, max_iterations
        The SE(3) edge residual and the solver's iteration limit.
    """

    method: Literal["gn", "lm", "dogleg"] = "gn"
    init: Literal["auto", "file", "odometry", "lago", "chordal"] = "auto"
    information: Literal["nearest_pd", "isotropic", "strict"] = "nearest_pd"
    certify: bool = True
    certificate: CertificateOptions = field(default_factory=CertificateOptions)
    robust: RobustMethod = "none"
    robust_scale: float | None = None
    incremental: bool = False
    se3_residual: Literal["geodesic", "g2o", "boxminus"] = "geodesic"
    max_iterations: int = 100


@dataclass(frozen=True, kw_only=True)
class OptimizeSummary:
    """What a run found; ``metrics`` is what ``metrics.json`` holds."""

    results: Path
    graph: PoseGraph
    optimised: PoseGraph
    initialisation: str
    init_seconds: float
    certificate: Certificate | None
    certificate_note: str
    robust: RobustResult
    metrics: dict


def read_pose_graph(path: Path, fmt: str | None = None, information: str = "nearest_pd") -> PoseGraph:
    """The graph in ``path`` (format detected unless ``fmt``), informations treated as ``information``."""
    spec = get_format(fmt) if fmt else detect(path, kind="posegraph")
    if "posegraph" not in spec.readers:
        raise FormatError(path, f"{spec.name} files hold no pose graph (they hold {sorted(spec.readers)}); "
                                "a pose graph is g2o or iSAM text")
    if spec.name == "g2o":
        return fill_missing_poses(spec.readers["posegraph"](path, information=information))
    return fill_missing_poses(spec.readers["posegraph"](path))  # iSAM text holds no poses


def _start(graph: PoseGraph, settings: OptimizeSettings, source: Path) -> tuple[PoseGraph, str, np.ndarray | None]:
    """The graph with its starting poses, how they were chosen, and the global start (when computed)."""
    init = settings.init
    if init == "odometry":
        # with a robust back-end, chain the odometry only: false closures must not shape the start
        base = graph.subset_edges(~graph.is_loop) if settings.robust != "none" else graph
        return graph.with_poses(chain_initialize(base)), init, None
    if init in ("lago", "chordal"):
        if (init == "lago") != (graph.dim == 2):
            raise DataError(f"init {init} is for {'2D' if init == 'lago' else '3D'} graphs; {source} is "
                            f"{graph.dim}D (use {'chordal' if graph.dim == 3 else 'lago'} or auto)")
        poses = global_initialize(graph)
        return graph.with_poses(poses), init, poses
    if init == "auto" and settings.robust == "none":
        # a global start wherever it costs less than the file's poses (without a robust back-end
        # every edge is trusted anyway, so false closures cannot mislead it)
        choice = choose_start(graph, se3_residual=settings.se3_residual)
        low, high = sorted((choice.file_chi2, choice.global_chi2))
        how = f"auto: {'global' if choice.is_global else 'file'} (chi2 {low:.6g} vs {high:.6g})"
        return graph.with_poses(choice.poses), how, choice.global_poses
    return graph, ("auto: robust seeding" if init == "auto" else init), None


def _solve(graph: PoseGraph, settings: OptimizeSettings, solver: SolverOptions, progress) -> RobustResult:
    scale = settings.robust_scale
    options = RobustOptions(method=settings.robust, solver=solver)
    if scale is not None and not (np.isfinite(scale) and scale > 0):  # gnc divided by 0, switchable inverted
        raise ConfigError(f"robust_scale must be a finite number > 0 (the kernel scale on chi2), got {scale!r}")
    if scale is not None:
        options = replace(options, dcs_phi=scale, switch_prior=scale, gnc_c2=scale)
    if settings.incremental and settings.robust != "none":
        return replay_incremental(graph, robust=options, progress=progress)
    return robust_optimize(graph, options, progress=progress)


def _certify(graph: PoseGraph, out: RobustResult, settings: OptimizeSettings, solver: SolverOptions,
             global_poses: np.ndarray | None):
    """(result, certificate or None, the line that says what happened, seconds of the whole check:
    polish, certificate and, when it fails, the restarts)."""
    res = out.result
    if not settings.certify:
        return res, None, "skipped (certify: false)", 0.0
    if settings.robust != "none":
        return res, None, "skipped (robust back-end: closures may be wrong)", 0.0
    if len(graph.prior_nodes) > 0:
        return res, None, "skipped (the graph has priors, which SE-Sync's problem does not)", 0.0
    t0 = time.perf_counter()
    check = certify_or_restart(graph, res, solver, global_poses, options=settings.certificate)
    seconds = time.perf_counter() - t0
    note = check.certificate.line() + " of SE-Sync's isotropic problem"
    if check.result is not None:
        res, note = check.result, note + f"; the solve from the {check.source} reached a lower cost and is kept"
    elif check.staircase is not None:
        note += f"; neither the global initialisation nor the staircase (rank {check.staircase.rank}) did better"
    return res, check.certificate, note, seconds


def run_optimize(settings: OptimizeSettings | None = None, *, graph: str | Path, fmt: str | None = None,
                 output: str | Path = Path("results"), write: str | Path | None = None, plot: bool = True,
                 bars: ProgressFactory = no_progress) -> OptimizeSummary:
    """Optimise the pose graph in file ``graph`` and write the run folder (see the module notes).

    ``write`` also writes the optimised graph there (g2o).  Returns the summary.
    """
    settings = settings or OptimizeSettings()
    source = Path(graph)
    t0 = time.perf_counter()
    g = read_pose_graph(source, fmt, settings.information)
    g.check_connected(str(source))
    with recorded_run(output, "optimize", settings) as results:
        before = g.poses.copy()
        solver = SolverOptions(method=settings.method, max_iterations=settings.max_iterations,
                               se3_residual=settings.se3_residual)
        t_init = time.perf_counter()
        g, how, global_poses = _start(g, settings, source)
        t_init = time.perf_counter() - t_init
        with bars(f"optimising {source.name}") as bar:
            out = _solve(g, settings, solver, bar)
        res, cert, note, check_s = _certify(g, out, settings, solver, global_poses)
        chi2_inliers = out.chi2_inliers if res is out.result else res.chi2_final  # another start: no robust kernel
        write_g2o(res.graph, results.file("graph.g2o"))
        if write is not None:
            write_g2o(res.graph, Path(write))
        if plot:
            plot_before_after(before, res.graph.poses, g, out.accepted, results.file("before_after.png"))
        metrics = {"graph": str(source), "poses": g.num_nodes, "edges": g.num_edges,
                   "loop_closures": int(g.is_loop.sum()), "initialisation": how, "init_s": t_init,
                   "method": settings.method, "robust": settings.robust, "information": settings.information,
                   "chi2_initial": res.chi2_initial, "chi2_final": res.chi2_final,
                   "chi2_inliers": chi2_inliers, "sesync_objective": sesync_objective(res.graph),
                   "iterations": res.iterations, "inner_iterations": out.inner_iterations,
                   "outer_iterations": out.outer_iterations, "converged": bool(res.converged),
                   "reason": res.reason, "rejected_loop_closures": int(np.sum(g.is_loop & ~out.accepted)),
                   "solve_s": out.time_s, "certificate_s": check_s, "total_s": time.perf_counter() - t0,
                   "global_optimum": note,
                   "certificate": None if cert is None else {
                       "certified": cert.certified, "epsilon": cert.epsilon, "lambda_min": cert.lambda_min,
                       "sesync_objective": cert.objective, "stationarity": cert.stationarity,
                       "lower_bound": cert.lower_bound, "relative_gap": cert.relative_gap,
                       "seconds": cert.seconds}}
        finish_run(results, metrics)
    return OptimizeSummary(results=results.path, graph=g, optimised=res.graph, initialisation=how,
                           init_seconds=t_init, certificate=cert, certificate_note=note, robust=out, metrics=metrics)


