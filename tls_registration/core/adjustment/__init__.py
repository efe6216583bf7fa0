"""Block adjustment of a TLS network on SE(3) with the geodetic quality measures (guide 4, 6.2.3, 6.3).

Unknowns: the pose ``T_project_scan`` of every scan that is neither frozen nor the datum scan, and the
project coordinates of every target (control or tie point) observed in a scan.  Poses are updated with
the project convention of :mod:`tls_registration.core.transforms`: a parent-frame (project-frame)
perturbation ``delta = (dt, dphi)``, ``R <- Exp(dphi) R``, ``t <- t + dt``.  Gauss-Newton on this minimal
parametrisation is iterated to convergence, warm-started from the previous solution.

Observations (each has an ``id``; ``v`` is always *predicted minus observed*, geodetic ``l + v = f(x)``):

* registration ``(i, j, T_ij)`` with ``x_i = T_ij x_j`` and a 6x6 covariance in the parent(i)-frame
  convention: ``v = delta(T_i^-1 T_j, T_ij)`` (6 components: dx dy dz rx ry rz, m and rad),
* inclination (roll, pitch of the scan, ``R = Rz(yaw) Ry(pitch) Rx(roll)``; equivalently the gravity
  direction in the scan frame): ``v = (roll, pitch)(R_k) - observed``,
* GNSS position of the scan origin (optionally an antenna offset in the scan frame) in the project frame,
* heading (compass, or the heading of a prior): yaw of the scan, ``R = Rz(yaw) Ry(pitch) Rx(roll)``, i.e. the
  azimuth of the scan's x axis ``atan2(R[1,0], R[0,0])`` counter-clockwise from project x:
  ``v = wrap(yaw(R_k) - observed)``,
* target observation: target ``c`` seen in scan ``k`` at ``p_scan``: ``v = R_k^T (X_c - t_k) - p_scan``,
* control coordinates of a target (total station), ``v = X_c - X_known``; targets without known
  coordinates are tie points.

Datum ('first' / 'levelled' / 'free' / 'control'): the datum defect of every connected component is found
numerically (null space of the design matrix within the 6 rigid motions of that component).  With 'first'
the first scan is fixed; 'levelled' fixes its position and heading by minimal constraints and estimates its
roll and pitch from the inclinometers; 'control' takes the datum from GNSS / control points; 'free' applies
inner constraints (minimum-norm solution, pseudo-inverse in the datum defect) over the scan poses.  Any
defect that the chosen datum leaves is removed with minimal constraints on one scan and reported in
``warnings``.

Efficiency: sparse normal equations; the covariance blocks the quality measures need (diagonal 6x6 blocks
and the cross blocks of every observed pair) are computed by block selected inversion (Takahashi
recursion on the block Cholesky factor) - never a dense Q_xx or Q_vv.

Modules: :mod:`.observations` (the observation kinds, each with its residual and Jacobian),
:mod:`.linear_system` (unknowns, design matrix, normal matrix), :mod:`.sparse_solver` (block Cholesky and
selected inverse), :mod:`.datum` (defect and constraints), :mod:`.initial_values`,
:mod:`.block_adjustment` (the network and its Gauss-Newton solve), :mod:`.marginals` (covariances from the
last factor), :mod:`.quality` (quality measures and results), :mod:`.snooping` (data snooping),
:mod:`.clusters` (cluster mode).
"""

from __future__ import annotations

from .block_adjustment import BlockAdjustment
from .clusters import cluster_adjustment
from .marginals import joint_pose_covariance, relative_covariances
from .observations import (
    CommonTiltPrior,
    ControlCoordinates,
    GnssObservation,
    Heading,
    Inclination,
    InclinometerOffsetPrior,
    Registration,
    TargetObservation,
)
from .quality import RHO_MGON, AdjustmentResult, ObservationResult, redundancy_class
from .sparse_solver import BlockFactor

_BlockFactor = BlockFactor  # the name test_adjustment.py imports

__all__ = [
    "Registration",
    "Inclination",
    "InclinometerOffsetPrior",
    "CommonTiltPrior",
    "Heading",
    "GnssObservation",
    "TargetObservation",
    "ControlCoordinates",
    "ObservationResult",
    "AdjustmentResult",
    "BlockAdjustment",
    "cluster_adjustment",
    "RHO_MGON",
    "redundancy_class",
    "relative_covariances",
    "joint_pose_covariance",
]
