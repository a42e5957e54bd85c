"""Pose-graph optimisation in SE(2) and SE(3).

Modules: ``residuals_se2``/``residuals_se3`` (batched residuals and analytic Jacobians),
``assembly`` (sparse normal equations), ``linear`` (sparse SPD solves), ``solver``
(Gauss-Newton, Levenberg-Marquardt, Powell's dog-leg), ``init_chain``/``init_lago``/
``init_chordal`` (initialisation), ``robust`` (robust loop closures), ``consistency``
(pairwise consistency of loop closures, for the robust start), ``incremental``, ``metrics`` and
``outliers`` (seeded false loop closures for experiments).
"""
