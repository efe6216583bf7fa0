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
directions"). The scatter of the normals ``S = mean(n n^T)`` of the ICP's samples (the planar voxels and
those on a planar ancestor, as above) gives their dominant direction (the eigenvector of its largest
eigenvalue; (0, 0, 1) for a floor).

A scan with (almost) no planar voxel facing away from that direction is **one plane** (a flat field, a
facade scanned face on, a floor only): its two translations within the plane and its rotation about the
normal cannot come from its surfaces, whatever the neighbour. Registering it keeps those three from the
prior and fits the other three to the plane, a registration in name only that still pulls its neighbours
(the bad-input corpus' `plane_only` case moved the good scans by 0.2-0.3 mm). It fails at ingest with that
reason, so the crew can rescan with something standing in view. One plane means both:

* fewer than ``min_off_plane`` (10) samples face away from the dominant normal by more than 20 deg (a
  wall, a kerb, a box, a target stand do; the noise of a floor seen at grazing incidence, 2.2 deg RMS on
  the simulated target field's 5 cm voxels, never does), and
* the normals scatter about the dominant one no more than their own noise explains (twice the RMS angle a
  voxel's noise gives its normal, ``sqrt(l0 / (n l1) + l0 / (n l2))`` from its point covariance's
  eigenvalues l0 <= l1 <= l2 and n points), or 1 deg: ground rolling by a few degrees carries the in-plane
  position in its shape, and the ICP's weak-direction test judges how well.

Two planes leave one translation open (along their intersection): that too is the ICP's weak-direction
test's to report, with the neighbour in view.

Both tests are about the ICP's means: a scan with targets (three or more, core/targets.py) is registered on
them and is not refused for its surfaces.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .icp.planes import voxel_planes
from .voxels import VoxelCloud

#: a planar voxel whose normal is more than this off the dominant one faces away from the dominant plane
OFF_PLANE_DEG = 20.0


@dataclass(frozen=True)
class NormalSpread:
    """The eigenvalues (ascending, sum 1) and eigenvectors (columns) of the normal scatter of ``n_planar``
    planar voxels, and ``n_off``: those more than :data:`OFF_PLANE_DEG` off the dominant normal
    (``axes[:, 2]``); ``n_planar`` 0 leaves the arrays empty."""

    eigenvalues: np.ndarray
    axes: np.ndarray
    n_planar: int
    n_off: int = 0
    noise_deg: float = 0.0  # the RMS angle the voxels' own noise gives their normals

    @property
    def spread_deg(self) -> float:
        """RMS angle of the normals away from the dominant normal direction (deg): asin(sqrt(l1 + l2))."""
        if self.n_planar == 0:
            return float("nan")
        off = float(min(1.0, max(0.0, self.eigenvalues[0] + self.eigenvalues[1])))
        return math.degrees(math.asin(math.sqrt(off)))


def normal_spread(vc: VoxelCloud, max_planarity: float = 0.04, min_points: int = 4) -> NormalSpread:
    """The scatter of the normals of ``vc``'s ICP samples: its voxels that are planes themselves or lie on
    a planar 2v-8v ancestor (core/icp/planes.py ``voxel_planes``: a target stand or a kerb is a plane at
    20 cm where the 5 cm voxels hold too few points); their noise from the voxels that are planes themselves."""
    if len(vc) == 0:
        return NormalSpread(np.zeros(0), np.zeros((3, 0)), 0)
    n = voxel_planes(vc, min_points, max_planarity, True)[1]
    sel = vc.planar(max_planarity=max_planarity)
    if len(n) == 0:
        return NormalSpread(np.zeros(0), np.zeros((3, 0)), 0)
    S = n.T @ n / len(n)
    w, V = np.linalg.eigh(S)
    cos = np.abs(n @ V[:, 2])
    n_off = int(np.count_nonzero(cos < math.cos(math.radians(OFF_PLANE_DEG))))
    ev = np.sort(np.asarray(vc.eigenvalues)[sel], axis=1)
    cnt = np.asarray(vc.counts)[sel].astype(float)
    with np.errstate(divide="ignore", invalid="ignore"):
        var = ev[:, 0] / (cnt * ev[:, 1]) + ev[:, 0] / (cnt * ev[:, 2])
    noise = math.degrees(math.sqrt(float(np.mean(np.nan_to_num(var, nan=0.0, posinf=0.0)))))
    return NormalSpread(np.clip(w, 0.0, 1.0), V, int(len(n)), n_off, noise)


def one_plane_reason(
    vc: VoxelCloud, min_off_plane: int, min_planar: int = 30, max_planarity: float = 0.04, min_points: int = 4
) -> str | None:
    """Why ``vc`` is one plane and cannot be registered, or None. A scan with fewer than ``min_planar`` planar
    voxels is not judged here (:func:`too_few_surfaces_reason` is)."""
    ns = normal_spread(vc, max_planarity, min_points)
    if ns.n_planar < min_planar or ns.n_off >= min_off_plane or ns.spread_deg > max(2.0 * ns.noise_deg, 1.0):
        return None
    nrm = ns.axes[:, 2] * np.sign(ns.axes[np.argmax(np.abs(ns.axes[:, 2])), 2])  # its largest component positive
    nrm = np.round(nrm, 2) + 0.0  # (no -0.00)
    return (
        f"one plane only: {ns.n_off} of its {ns.n_planar} surface voxels face away from the plane normal to "
        f"({nrm[0]:.2f}, {nrm[1]:.2f}, {nrm[2]:.2f}) by more than {OFF_PLANE_DEG:g} deg (min_off_plane "
        f"{min_off_plane}), the rest within {ns.spread_deg:.1f} deg RMS (their noise {ns.noise_deg:.1f} deg): "
        "the two translations within the plane and the rotation about its normal cannot be registered; "
        "rescan with walls or objects in view"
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
