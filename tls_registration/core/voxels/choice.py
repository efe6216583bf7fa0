"""``scene_preset: auto``: the reduction voxel chosen from a scan's own extent, point spacing and noise.

The guide's Table 2 gives the voxel by the type of scene, i.e. roughly by the laser scan range: the
extent of the scan picks that row (:func:`~.sizes.extent_preset`). A Table 2 voxel assumes a survey
scanner's dense sampling and millimetre noise; a sparse or noisy scan (a compact scanner at 30,000
rays, a robot's or a mobile mapper's lidar) needs a coarser voxel, because the ICP's samples and planes
are voxels that must *be planes*. The model, for the scan's surfaces with the area per point ``s^2``
(s: the spacing; ``s1 s2`` of the two angular steps for an anisotropic pattern) and the measured range
noise sigma (core/noise.py ``ScanNoise``):

* points: a voxel of edge v cut by a plane holds ``n ~ v^2 / s^2`` points. A plane fitted to n
  points leaves n - 3 degrees of freedom for its thickness, and its normal has the angular sigma
  ``sqrt(12 / n) sigma / v``; ``n >= min_points`` (8: 5 dof, and a normal good to 0.05 rad at the edge
  the noise rule gives) asks ``v >= sqrt(min_points) s``. With s^2 = s1 s2 this also spans two scan lines
  (rings of a multi-beam lidar) as long as ``s2 <= 8 s1``: a voxel holding one line is a line, not a plane;
* noise: the points scatter ``sigma`` about the plane; the surface variation of a fully cut voxel is
  ``lambda_min / sum(lambda) ~ sigma^2 / (v^2 / 6)``. The ICP keeps a voxel as a plane up to
  ``icp.max_planarity`` (0.04); at the expected value half the planes would be refused, so the rule asks
  for half of it: ``v >= sqrt(12 / max_planarity) sigma`` (17 sigma: 3.5 cm at 2 mm, 35 cm at 2 cm).

The sampling is measured, not assumed (:func:`sampling_of`): the area per point from the scan's own
planar voxels (a plane voxel of n points whose in-plane eigenvalues are l1, l2 covers ``12 sqrt(l1 l2)``
m^2, a uniform rectangle's; divided by n it is the area per point there; the median over the points of
the planar voxels of a coarse level: half the scan's points lie where the spacing is at most this, so at
the voxel of the points rule most of the points are in voxels of ``min_points`` or more). The
nearest-neighbour spacing (core/noise.py ``point_spacing``) would not do: it sees only the finer step of
an anisotropic pattern (along the rings of a multi-beam lidar), not the area per point.

The voxel is the Table 2 voxel of the extent doubled until it meets both (``v0 2^k``: the coarser cloud is
merged exactly from the finer one's moments, :meth:`VoxelCloud.coarsen`), at most ``max_voxel_m`` (then
the reason says that the data would want more). It is never finer than the Table 2 voxel of the extent.
Doubling, not the smallest whole multiple ``k v0`` that meets the rule: on the simulated scanner
profiles the whole multiples (often the 25 cm of the urban row itself) registered a few more scans but
left several times more adjusted poses confidently wrong (docs/BENCHMARKS.md, scanner profiles): a wrong
pose stated as certain is the worst outcome.

One voxel per project: every registration compares two scans' voxel models, the correspondence
distances, kernels, plane thickness limits and surface-bias patches of the ICP scale with the voxel, and
the block adjustment combines the registrations. Scans reduced at different voxels would pair planes
of different support (a curved surface is flatter in a small voxel: a bias between the two scans' plane
positions of the order of the curvature sagitta), so the project voxel is decided from the first scan
(:class:`VoxelChoice`) and every later scan is reduced at it; a later scan that alone would need a
coarser one says so in its status record.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from .cloud import VoxelCloud
from .sizes import PRESETS

#: points a plane voxel needs (see the module docstring)
MIN_PLANE_POINTS = 8
#: the coarsest voxel ``auto`` chooses (m)
MAX_AUTO_VOXEL_M = 1.0


@dataclass(frozen=True)
class VoxelChoice:
    """The reduction voxel ``scene_preset: auto`` chose, and why.

    voxel_m: the chosen edge; preset / preset_voxel_m: the Table 2 row of the extent and its voxel;
    extent_m: the scan's extent (90th percentile of the horizontal range); spacing_m: the point spacing on
    its surfaces (square root of the median area per point, :func:`sampling_of`; nan: unknown), range_m
    the scan's median range; noise_m: the range noise the rule used (``noise_measured`` False: the noise
    module's default, nothing measured; measured at the Table 2 voxel, with its coarser levels);
    need_points_m, need_noise_m: the least edge each rule allows; min_points: the points rule's count;
    capped: the data want more than ``max_voxel_m``.
    """

    voxel_m: float
    preset: str
    preset_voxel_m: float
    extent_m: float
    spacing_m: float
    range_m: float
    noise_m: float
    noise_measured: bool
    need_points_m: float
    need_noise_m: float
    min_points: int
    capped: bool

    @property
    def need_m(self) -> float:
        """The finest voxel the data carry (the larger of the two rules; 0 without data)."""
        return max(self.need_points_m, self.need_noise_m, 0.0)

    def text(self) -> str:
        """'voxel 0.20 m: Table 2 large interior from extent 42 m; spacing 7 cm ... needs >= 0.20 m ...'."""
        head = (
            f"voxel {self.voxel_m:.2f} m: Table 2 '{self.preset.replace('_', ' ')}' ({self.preset_voxel_m:.2f} m) "
            f"from extent {self.extent_m:.0f} m"
        )
        why = []
        if math.isfinite(self.need_points_m) and self.need_points_m > 0:
            why.append(
                f"spacing {self.spacing_m * 100:.1f} cm at median range {self.range_m:.1f} m needs "
                f">= {self.need_points_m:.2f} m for {self.min_points} points"
            )
        else:
            why.append("spacing unknown")
        what = "measured" if self.noise_measured else "default (not measured)"
        why.append(f"noise {self.noise_m * 1e3:.1f} mm ({what}) needs >= {self.need_noise_m:.2f} m to be a plane")
        tail = f"; capped: the data want {self.need_m:.2f} m" if self.capped else ""
        return f"{head}; {'; '.join(why)}{tail}"

    def to_dict(self) -> dict:
        return asdict(self) | {"need_m": self.need_m, "reason": self.text()}

    def values(self) -> dict:
        """The ``/tls/network/status`` values (strings)."""
        return {
            "voxel_m": f"{self.voxel_m:.3f}",
            "voxel_preset": self.preset,
            "voxel_need_m": f"{self.need_m:.3f}",
            "voxel_reason": self.text(),
        }


def weighted_median(x: np.ndarray, w: np.ndarray) -> float:
    """The value below which half the weight ``w`` of ``x`` lies."""
    o = np.argsort(x)
    c = np.cumsum(np.asarray(w, float)[o])
    return float(np.asarray(x)[o][np.searchsorted(c, 0.5 * c[-1])])


def sampling_of(vc: VoxelCloud, max_planarity: float = 0.04, min_points: int = 12, min_voxels: int = 30) -> float:
    """The point spacing on a reduced scan's surfaces (m; see the module docstring): the square root of
    the median area per point of its planar voxels (``min_points``, surface variation <= ``max_planarity``,
    in-plane spread ``l2 >= 0.1 l1``) at the level 8v (else 4v, 16v, 2v, v: the first with ``min_voxels`` of
    them), weighted by the voxels' points (:func:`weighted_median`). A coarse level, because at a fine one
    only the densest surfaces (near the scanner, under its zenith) hold ``min_points``. Half the points
    lie where a voxel of edge ``sqrt(k) s`` holds k points or more. nan without planar voxels."""
    if vc is None or not len(vc):
        return float("nan")
    had = "_coarser" in vc.__dict__
    try:
        for f in (8, 4, 16, 2, 1):
            lvl = vc.coarsen(f)
            e = lvl.eigenvalues
            with np.errstate(invalid="ignore", divide="ignore"):
                ok = (lvl.counts >= min_points) & (lvl.planarity <= max_planarity) & (e[:, 1] >= 0.1 * e[:, 2])
            if ok.sum() < min_voxels:
                continue
            # a uniform rectangle of sides a, b has the in-plane variances a^2 / 12, b^2 / 12
            cover = 12.0 * np.sqrt(np.maximum(e[ok, 1] * e[ok, 2], 0.0))
            return float(np.sqrt(weighted_median(cover / lvl.counts[ok], lvl.counts[ok])))
    finally:
        if not had:
            vc.drop_coarser()
    return float("nan")


def choose_voxel(
    preset: str,
    extent_m: float,
    spacing_m: float,
    range_m: float,
    noise_m: float,
    noise_measured: bool = True,
    max_planarity: float = 0.04,
    min_points: int = MIN_PLANE_POINTS,
    max_voxel_m: float = MAX_AUTO_VOXEL_M,
) -> VoxelChoice:
    """The voxel of ``scene_preset: auto`` for a scan (see the module docstring): the Table 2 voxel of
    ``preset`` (the extent's row) doubled until a voxel holds ``min_points`` points at the scan's
    surface spacing ``spacing_m`` (:func:`sampling_of`; ``range_m``, its median
    range, is reported) and is a plane at ``noise_m`` (surface variation at most half of
    ``max_planarity``); at most ``max_voxel_m`` (never below the Table 2 voxel)."""
    v0 = PRESETS[preset]
    known = math.isfinite(spacing_m) and spacing_m > 0
    need_pts = math.sqrt(min_points) * spacing_m if known else 0.0
    need_noise = math.sqrt(12.0 / max_planarity) * noise_m if noise_m > 0 and math.isfinite(noise_m) else 0.0
    need = max(need_pts, need_noise)
    # doubled from the Table 2 voxel (exact from its moments) until it meets both, at most top
    v = v0
    top = max(v0, max_voxel_m)
    while v < need * (1 - 1e-9) and 2 * v <= top * (1 + 1e-9):
        v *= 2
    return VoxelChoice(
        voxel_m=round(v, 6),
        preset=preset,
        preset_voxel_m=v0,
        extent_m=float(extent_m),
        spacing_m=float(spacing_m),
        range_m=float(range_m),
        noise_m=float(noise_m),
        noise_measured=bool(noise_measured),
        need_points_m=float(need_pts),
        need_noise_m=float(need_noise),
        min_points=int(min_points),
        capped=bool(v < need * (1 - 1e-9)),
    )
