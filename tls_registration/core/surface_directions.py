"""What a scan's surfaces can give a registration, judged from the scan alone before any is tried: enough
planes (the ICP's samples and targets), in more than one direction (guide 5.3, Figure 8: a sheet of paper on a
table fixes three degrees of freedom; folded over the table's edge, five).

**Too few surfaces.** The ICP's source samples and target planes are the voxels that are planes, at the
project voxel or borrowed from a 2v, 4v or 8v ancestor (core/icp/planes.py ``voxel_planes``), and it accepts
no registration from fewer than ``icp.min_correspondences``. A scan with fewer such voxels can be neither
the source nor the target of an accepted registration against any neighbour, so it fails at ingest with its
point spacing and range (points metres apart at kilometres: a scan in millimetres read as metres; or a
voxel too fine for a sparse scanner) instead of after a global search against every registered scan (the
bad-input corpus' `km_units` case spent 50 s there and ended placed by its prior).

Point-to-plane ICP determines a translation along a direction d only through surfaces whose normals have a
component along d, and a rotation only through normals with a lever arm about the axis (guide 6.3, "weak
directions"). The scatter of a scan's surface normals ``S = mean(n n^T)`` over its planar voxels tells, from
the scan alone, how many independent normal directions it holds: its eigenvalues sum to 1; one plane gives
(0, 0, 1), two planes (a floor and a wall) (0, a, 1 - a), a room three non-zero values.

A scan whose second eigenvalue is ~0 is **one plane** (a flat field, a facade scanned face on, a scan of a
floor only): its two translations within the plane and its rotation about the normal cannot come from its
data, whatever the neighbour. Registering it keeps those three from the prior and fits the other three to
the plane, a registration in name only, that still pulls its neighbours (the bad-input corpus' `plane_only`
case moved the good scans by 0.2-0.3 mm). It fails at ingest with that reason, so the crew can rescan with
something standing in view. Two planes leave one translation open (along their intersection): that is the
ICP's weak-direction test's to report, with the neighbour in view, not a reason to refuse the scan.

Each planar voxel weighs the same: at one voxel size, that is its surface area. The second eigenvalue is the
mean squared sine of the normals' angles away from the dominant direction (for small angles), so the
default 1e-3 is an RMS spread of 1.8 deg: a scan whose surfaces all lie within about 2 deg of one plane.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .icp.planes import voxel_planes
from .voxels import VoxelCloud


@dataclass(frozen=True)
class NormalSpread:
    """The eigenvalues (ascending, sum 1) and eigenvectors (columns) of the normal scatter of ``n_planar``
    planar voxels; ``n_planar`` 0 leaves both empty."""

    eigenvalues: np.ndarray
    axes: np.ndarray
    n_planar: int

    @property
    def spread_deg(self) -> float:
        """RMS angle of the normals away from the dominant normal direction (deg): asin(sqrt(l1 + l2))."""
        if self.n_planar == 0:
            return float("nan")
        off = float(min(1.0, max(0.0, self.eigenvalues[0] + self.eigenvalues[1])))
        return math.degrees(math.asin(math.sqrt(off)))


def normal_spread(vc: VoxelCloud, max_planarity: float = 0.04) -> NormalSpread:
    """The scatter of the normals of ``vc``'s planar voxels (:meth:`VoxelCloud.planar`)."""
    sel = vc.planar(max_planarity=max_planarity) if len(vc) else np.zeros(0, bool)
    n = np.asarray(vc.normals)[sel] if len(vc) else np.zeros((0, 3))
    if len(n) == 0:
        return NormalSpread(np.zeros(0), np.zeros((3, 0)), 0)
    S = n.T @ n / len(n)
    w, V = np.linalg.eigh(S)
    return NormalSpread(np.clip(w, 0.0, 1.0), V, int(len(n)))


def one_plane_reason(
    vc: VoxelCloud, min_second: float, min_planar: int = 30, max_planarity: float = 0.04
) -> str | None:
    """Why ``vc`` is one plane and cannot be registered, or None. A scan with fewer than ``min_planar`` planar
    voxels is not judged here (the ICP's own tests speak for it)."""
    ns = normal_spread(vc, max_planarity)
    if ns.n_planar < min_planar or ns.eigenvalues[1] >= min_second:
        return None
    nrm = ns.axes[:, 2]
    return (
        f"one plane only: the normals of its {ns.n_planar} surface voxels lie within {ns.spread_deg:.1f} deg "
        f"(RMS) of ({nrm[0]:.2f}, {nrm[1]:.2f}, {nrm[2]:.2f}) (second eigenvalue of their scatter "
        f"{ns.eigenvalues[1]:.1e} < min_normal_spread {min_second:g}): the two translations within the plane "
        "and the rotation about its normal cannot be registered; rescan with walls or objects in view"
    )


def too_few_surfaces_reason(
    vc: VoxelCloud, min_planes: int, min_points: int, max_planarity: float, spacing_m: float | None = None
) -> str | None:
    """Why ``vc`` has too few planes to register (fewer than ``min_planes`` usable voxels, the ICP's own
    rule: :func:`~.icp.planes.voxel_planes` with ``min_points`` and ``max_planarity``), or None."""
    quick = int(np.count_nonzero(vc.planar(min_points, max_planarity))) if len(vc) else 0
    if quick >= min_planes:
        return None
    n = len(voxel_planes(vc, min_points, max_planarity, True)[0]) if len(vc) else 0
    if n >= min_planes:
        return None
    where = ""
    if spacing_m is not None and math.isfinite(spacing_m) and spacing_m > 0:
        where = f"; its points lie {_metres(spacing_m)} apart (median nearest neighbour)"
        if len(vc):
            r = float(np.median(np.linalg.norm(vc.centroids - _origin(vc), axis=1)))
            where += f" at a median range of {_metres(r)}"
    hint = (
        ": check the units (millimetres read as metres?)"
        if spacing_m is not None and math.isfinite(spacing_m) and spacing_m > 8 * vc.voxel_size
        else ""
    )
    return (
        f"too few surfaces to register: {n} of {len(vc)} voxels of {vc.voxel_size:g} m (or their 2-8x coarser "
        f"parents) are planes, an accepted registration needs icp.min_correspondences {min_planes}{where}{hint}"
    )


def _metres(x: float) -> str:
    return f"{x / 1000:.1f} km" if x >= 1000 else f"{x:.2f} m" if x >= 1 else f"{x * 100:.1f} cm"


def _origin(vc: VoxelCloud) -> np.ndarray:
    return np.zeros(3) if vc.viewpoint is None else np.asarray(vc.viewpoint, float)
