"""Scan registration (ICP) in 2D and 3D, one module per step of the UAV design's ICP.

Public API::

    from posekit.registration import icp_2d, icp_3d, IcpConfig, IcpResult, build_target

    target = build_target(points_target, search="boxing", dim=2)   # reusable index
    result = icp_2d(points_source, target, T_target_source_init)   # (3, 3) guess or None
    if result:                                                     # result.converged
        T, cov = result.T_target_source, result.covariance         # (3,3), (3,3) x, y, theta

Modules: :mod:`.preprocess` (step 1), :mod:`.search_boxing` / :mod:`.search_kdtree` /
:mod:`.search_brute` (step 2), :mod:`.weighting` (3), :mod:`.rejection` (4),
:mod:`.residuals` (5), :mod:`.minimize` (6), :mod:`.metric_steps` (5–6 per metric, the
strategies of the loop), :mod:`.icp` (7, the loop), :mod:`.covariance`
(Censi 2007), :mod:`.pose_prior` (a Gaussian prior on the pose), :mod:`.config` (settings), :mod:`.result`; :mod:`.compiled` the optional
numba engine (extra ``fast``, ``IcpConfig.engine``) with its kernels in
:mod:`.compiled_search` and :mod:`.compiled_kernels`.
"""

from posekit.registration.config import (
    ConvergenceConfig,
    CovarianceConfig,
    IcpConfig,
    MinimizerConfig,
    PreprocessConfig,
    RejectionConfig,
    SearchConfig,
    WeightingConfig,
)
from posekit.registration.icp import icp_2d, icp_3d
from posekit.registration.pose_prior import PosePrior
from posekit.registration.rejection import AdaptiveThreshold
from posekit.registration.result import IcpResult
from posekit.registration.target import Target, build_target

__all__ = [
    "AdaptiveThreshold",
    "ConvergenceConfig",
    "CovarianceConfig",
    "IcpConfig",
    "IcpResult",
    "MinimizerConfig",
    "PosePrior",
    "PreprocessConfig",
    "RejectionConfig",
    "SearchConfig",
    "Target",
    "WeightingConfig",
    "build_target",
    "icp_2d",
    "icp_3d",
]
