"""Scan noise: a scan's range noise and point spacing measured from its own data.

The acceptance tests, kernels, plane thicknesses, surface bias and covariances of the ICP all scale with
the scanner's 1-sigma range noise. A survey scanner has 0.5 mm at 5 m, a compact one or a robot's lidar
1-3 cm; one configured value fits none of them, so every scan measures its own (:func:`estimate_noise`).

The model. A voxel cut by a plane holds n points scattered about it; along the plane's normal their
spread is the range noise projected on the normal, ``sigma_r |cos i|`` (i: incidence, the angle between
the ray and the normal; the noise is along the ray), plus the surface's own roughness and curvature. The
smallest eigenvalue of the voxel's point covariance (population, /n) estimates that normal variance with
the three plane parameters fitted: ``E[lambda_min] ~ sigma_n^2 (n - 3) / n``. So each planar voxel gives
``sigma_r = sqrt(lambda_min n / (n - 3)) / |cos i|``.

Which voxels: at least ``min_points`` points; spread in two directions (``lambda_mid / lambda_max >=
min_spread``: a scan line or a pole is no plane); thin (``lambda_min / lambda_mid <= max_thickness``);
facing the scanner (``|cos i| >= min_cos_incidence``, so that dividing by it does not amplify the
noise). Voxels whose thickness is curvature or an edge are thicker than the noise: they form the upper
tail of the distribution: the estimate is the median of the voxels within a factor 3 of its
shortest-half mode (the median of the densest half, which ignores up to half the voxels on one side).
The voxel edge is the finest of the scan's own levels (the reduction voxel merged by 2, 4, 8, ... from
its exact moments, up to ``max_voxel_m``) that has ``min_voxels / 2`` such voxels in the range bin and
is at least ``40 sigma`` (in a voxel thinner than that the noise is a good part of the voxel's spread
and the planar-voxel tests select the voxels whose noise happens to be small: the estimate would be
low): a fine voxel holds the least curvature.

Over range: the voxels are binned by range; where the bins' estimates grow with range (slope significant
against their scatter) the model is ``a + b r`` (least squares), else a constant.

Over incidence: a phase scanner's noise grows at grazing incidence (the footprint spreads along the ray);
the model is ``(a + b r) (1 + c (1 / cos i - 1))`` (the secant capped at 80 deg), c fitted to the planar
voxels down to 75 deg (:data:`INCIDENCE_FIT_MIN_COS`; the noise itself comes from those facing the
scanner) together with the range terms, robustly (:func:`_incidence_model`); c = 0 unless the slope is
significant. Why: on the simulated scanner profiles every scan outside 20 % of its median true noise had
an incidence term (the median point of a hall lies on its floor at 70-80 deg), none of those without
(docs/BENCHMARKS.md, scanner profiles). With c > 0 the bins' noise is taken at normal incidence and
``sigma_m`` is the median over the scan's points of the model at each voxel's range and incidence
(:func:`voxel_secant_excess`). A rough or slightly curved surface at grazing incidence thickens the same
way (its thickness over cos i): on a sub-millimetre scanner that can show as an incidence term. Point spacing comes
from the scan's points (:func:`point_spacing`): the angular step of an organised cloud's rows and
columns, else the nearest-neighbour distance (over the range: the angular step).

Too few planar voxels: the configured default (``noise.default_m``), flagged with the reason
(:attr:`ScanNoise.fallback`). The estimate is made from the reduced cloud (``/tls/scans``), so the
ingest stage, the offline session and the ICP node get the same value from the same voxels.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from .config import FRACTION, POSITIVE, load_section
from .voxels import VoxelCloud, pack_keys, unpack_keys
from .voxels.choice import weighted_median

#: a voxel thinner than this many sigmas passes the thickness test only where its noise is small
MIN_VOXEL_SIGMAS = 40.0


@dataclass
class NoiseConfig:
    """Params section ``noise``: how a scan's range noise is measured (:func:`estimate_noise`).

    default_m: the noise used (and flagged) when a scan has too few planar voxels to measure it.
    floor_m: the least pair noise the ICP's thresholds and covariance take (:func:`pair_noise`). The
        covariance models (surface bias, kernel floor) were validated at 2 mm; below that the simulated
        campaigns show registrations stated tighter than they are (the corridor: blunders detected in
        correct registrations at the measured 1.2 mm), so a scan quieter than this is treated as this
        noisy (conservative: wider sigmas, a more lenient RMS test). 0: the measurement as it is.
    min_points: points a voxel needs to give a thickness (its normal variance has n - 3 dof).
    min_voxels: planar voxels a level needs for an estimate.
    min_spread, max_thickness, min_cos_incidence: the planar-voxel tests (see the module docstring).
    max_voxel_m: the coarsest voxel edge tried.
    max_points_nn: unorganised clouds above this many points: the nearest-neighbour spacing from a
        random subset of this size, scaled by sqrt(subset / points) (surface density ~ points).
    """

    default_m: float = field(default=0.002, metadata=POSITIVE)
    floor_m: float = field(default=0.002, metadata={"min": 0})
    min_points: int = field(default=20, metadata={"min": 5})
    min_voxels: int = field(default=30, metadata={"min": 3})
    min_spread: float = field(default=0.1, metadata=FRACTION)
    max_thickness: float = field(default=0.5, metadata=FRACTION)
    min_cos_incidence: float = field(default=0.5, metadata=FRACTION)
    max_voxel_m: float = field(default=1.6, metadata=POSITIVE)
    max_points_nn: int = field(default=300_000, metadata={"min": 1000})

    @classmethod
    def from_dict(cls, d: dict | None) -> NoiseConfig:
        return load_section(cls, d, "noise")


@dataclass
class ScanNoise:
    """A scan's measured range noise and point spacing.

    sigma_m: the 1-sigma range noise (m) the registration uses: the shortest-half mode of the planar
        voxels' estimates (the noise where the scan's planes are), or ``default_m`` on a fallback.
    a_m, b: the range model ``sigma(r) = a_m + b r`` at normal incidence (b = 0: constant, the data do not
        show a slope); c: its incidence term, ``sigma(r, i) = (a_m + b r) (1 + c (1 / cos i - 1))`` (0: none
        shown by the data).
    median_range_m: median range of the supporting voxels.
    n_voxels: supporting planar voxels; voxel_m: their edge.
    spacing_m: median point spacing on the surfaces (m); angular_step_deg: the angular step (deg) along
        (rows, columns) of an organised cloud, or (step, step) from the nearest-neighbour spacing over
        the range; spacing_method: ``grid``, ``nearest neighbour`` or ``none``.
    fallback: no measurement (too few planar voxels): ``sigma_m`` is the default; reason says why.
    """

    sigma_m: float
    a_m: float = 0.0
    b: float = 0.0
    median_range_m: float = float("nan")
    n_voxels: int = 0
    voxel_m: float = float("nan")
    spacing_m: float = float("nan")
    angular_step_deg: tuple[float, float] = (float("nan"), float("nan"))
    spacing_method: str = "none"
    fallback: bool = False
    reason: str = ""
    c: float = 0.0

    def at_range(self, r, cos_incidence=None) -> np.ndarray:
        """sigma(r, i) of the model ``(a + b r) (1 + c (1 / cos i - 1))`` (the secant capped at 80 deg;
        without ``cos_incidence``: at normal incidence; the default everywhere on a fallback)."""
        r = np.asarray(r, float)
        if self.fallback:
            return np.full_like(r, self.sigma_m)
        out = self.a_m + self.b * r
        if self.c and cos_incidence is not None:
            sec = np.minimum(1.0 / np.maximum(np.abs(np.asarray(cos_incidence, float)), 1e-9), MAX_SECANT)
            out = out * (1.0 + self.c * (sec - 1.0))
        return out

    def with_spacing(self, spacing: tuple[float, tuple[float, float], str]) -> ScanNoise:
        self.spacing_m, self.angular_step_deg, self.spacing_method = spacing
        return self

    def text(self) -> str:
        """One line for the crew, the statistics one step away in :meth:`values`."""
        if self.fallback:
            return f"noise {self.sigma_m * 1e3:.2f} mm (default: {self.reason})"
        model = f" ({self.a_m * 1e3:.2f} mm + {self.b * 1e6:.0f} ppm x range)" if self.b > 0 else ""
        if self.c > 0:
            model += f" (x (1 + {self.c:.2f} (1/cos(incidence) - 1)))"
        return (
            f"noise {self.sigma_m * 1e3:.2f} mm{model} from {self.n_voxels} planar voxels of "
            f"{self.voxel_m:.2f} m, spacing {self.spacing_m * 1e3:.1f} mm"
        )

    def values(self) -> dict:
        """The ``/tls/network/status`` values (strings), prefixed ``noise_``."""
        v = {
            "noise_mm": f"{self.sigma_m * 1e3:.3f}",
            "noise_a_mm": f"{self.a_m * 1e3:.3f}",
            "noise_b_ppm": f"{self.b * 1e6:.1f}",
            "noise_c_incidence": f"{self.c:.3f}",
            "noise_voxels": str(self.n_voxels),
            "noise_voxel_m": f"{self.voxel_m:.3f}",
            "noise_median_range_m": f"{self.median_range_m:.2f}",
            "noise_fallback": str(self.fallback).lower(),
            "spacing_mm": f"{self.spacing_m * 1e3:.2f}",
            "angular_step_deg": " ".join(f"{x:.4f}" for x in self.angular_step_deg),
            "spacing_method": self.spacing_method,
        }
        if self.reason:
            v["noise_reason"] = self.reason
        return v

    def to_dict(self) -> dict:
        d = asdict(self)
        d["angular_step_deg"] = list(self.angular_step_deg)
        return {k: (None if isinstance(x, float) and not np.isfinite(x) else x) for k, x in d.items()}


def shortest_half_mode(x: np.ndarray) -> float:
    """The median of the densest half of ``x`` (the shortest interval holding half the values): a
    location estimate that ignores up to half the values on one side (here: voxels thickened by
    curvature, edges or roughness)."""
    s = np.sort(np.asarray(x, float))
    n = len(s)
    if n == 0:
        return float("nan")
    h = (n + 1) // 2
    i = int(np.argmin(s[h - 1 :] - s[: n - h + 1]))
    return float(np.median(s[i : i + h]))


def trimmed_median(x: np.ndarray, k: float = 3.0) -> float:
    """The median of ``x`` within a factor ``k`` of its shortest-half mode: the mode finds the planes'
    cluster whatever the tail of thick voxels (curvature, edges), the median within it is the less
    biased location of a skewed cluster (sample sigmas of 20-100 points)."""
    m0 = shortest_half_mode(x)
    if not np.isfinite(m0):
        return m0
    x = np.asarray(x, float)
    kept = x[(x <= k * m0) & (x >= m0 / k)]
    return float(np.median(kept)) if len(kept) else m0


#: a voxel's plane counts as parallel to a voxel face when its normal's largest axis component is at least this
FACE_PARALLEL_COS = 0.9


def face_merged(vc: VoxelCloud) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(counts, smallest eigenvalue, middle eigenvalue) of every voxel merged from its exact moments with its
    two face neighbours along the grid axis nearest its normal, where that normal is within
    :data:`FACE_PARALLEL_COS` of the axis (a floor, a wall parallel to the grid); the voxel's own otherwise.

    Why: a plane running parallel to a voxel face at a distance delta loses the points whose noise exceeds
    delta to the neighbouring voxel (the voxel faces cut the range noise: the surface-bias physics of
    core/icp/covariance.py). With delta ~ 0 (a floor at a round instrument height below a levelled scanner)
    each voxel holds a half-normal of spread ``0.60 sigma``: the estimate comes out 40 % low. The column of
    three voxels along the normal holds both halves; with nothing beside the plane the neighbours are empty
    (or hold the tail) and the merge changes nothing."""
    n = vc.counts.astype(float)
    lam0, lam1 = vc.eigenvalues[:, 0].copy(), vc.eigenvalues[:, 1].copy()
    if len(vc) == 0:
        return n, lam0, lam1
    ax = np.argmax(np.abs(vc.normals), axis=1)
    par = np.abs(vc.normals[np.arange(len(vc)), ax]) >= FACE_PARALLEL_COS
    rows = np.flatnonzero(par & (vc.counts >= 3))
    if not len(rows):
        return n, lam0, lam1
    idx = unpack_keys(vc.keys[rows])
    N = n[rows].copy()
    S1 = vc.centroids[rows] * N[:, None]
    S2 = (vc.covariances[rows] + np.einsum("ij,ik->ijk", vc.centroids[rows], vc.centroids[rows])) * N[:, None, None]
    for step in (-1, 1):
        nb = idx.copy()
        nb[np.arange(len(rows)), ax[rows]] += step
        k = pack_keys(nb)
        j = np.minimum(np.searchsorted(vc.keys, k), len(vc) - 1)
        hit = vc.keys[j] == k
        jj, m = j[hit], n[j[hit]]
        N[hit] += m
        S1[hit] += vc.centroids[jj] * m[:, None]
        S2[hit] += (vc.covariances[jj] + np.einsum("ij,ik->ijk", vc.centroids[jj], vc.centroids[jj])) * m[:, None, None]
    mu = S1 / N[:, None]
    C = S2 / N[:, None, None] - np.einsum("ij,ik->ijk", mu, mu)
    ev = np.linalg.eigvalsh(0.5 * (C + np.swapaxes(C, 1, 2)))
    n[rows], lam0[rows], lam1[rows] = N, np.maximum(ev[:, 0], 0.0), ev[:, 1]
    return n, lam0, lam1


#: the incidence term is fitted to the planar voxels down to this incidence cosine (75 deg: the leverage a
#: grazing floor gives); the noise itself is measured on those facing the scanner (``min_cos_incidence``)
INCIDENCE_FIT_MIN_COS = 0.25


def _voxel_sigmas(vc: VoxelCloud, cfg: NoiseConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(range noise per planar voxel, range of the voxel, its incidence cosine) at this level (voxels
    parallel to a face merged with their face neighbours: :func:`face_merged`), down to the incidence
    cosine :data:`INCIDENCE_FIT_MIN_COS`."""
    n, lam0, lam1 = face_merged(vc)
    e = np.c_[lam0, lam1, vc.eigenvalues[:, 2]]
    ok = n >= cfg.min_points
    with np.errstate(invalid="ignore", divide="ignore"):
        ok &= e[:, 1] >= cfg.min_spread * e[:, 2]
        ok &= e[:, 0] <= cfg.max_thickness * e[:, 1]
    c = vc.centroids[ok] - (np.zeros(3) if vc.viewpoint is None else vc.viewpoint)
    r = np.linalg.norm(c, axis=1)
    cos = np.abs(np.einsum("ij,ij->i", vc.normals[ok], c)) / np.maximum(r, 1e-9)
    keep = cos >= min(cfg.min_cos_incidence, INCIDENCE_FIT_MIN_COS)
    nn = n[ok][keep]
    sig = np.sqrt(np.maximum(e[ok, 0][keep], 0.0) * nn / (nn - 3.0)) / cos[keep]
    return sig, r[keep], cos[keep]


#: range bins of the estimate (m): octaves, the scanner's noise changes over range more than within one
RANGE_EDGES = (0.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0, 128.0, 256.0, np.inf)


def _range_model(rb: np.ndarray, sb: np.ndarray, wb: np.ndarray) -> tuple[float, float]:
    """(a, b) of ``sigma(r) = a + b r`` from the range bins' estimates (weighted by their voxels); b = 0
    (a = the weighted median) unless the slope is positive and significant (more than 3 of its standard
    errors from the bins' scatter about the line)."""
    order = np.argsort(sb)
    cw = np.cumsum(wb[order])
    const = float(sb[order][np.searchsorted(cw, 0.5 * cw[-1])])
    if len(rb) < 3:
        return const, 0.0
    A = np.c_[np.ones(len(rb)), rb] * np.sqrt(wb)[:, None]
    (a, b), *_ = np.linalg.lstsq(A, sb * np.sqrt(wb), rcond=None)
    res = sb - (a + b * rb)
    s2 = float(np.sum(wb * res**2) / (len(rb) - 2)) / float(np.mean(wb))
    try:
        se_b = float(np.sqrt(s2 * np.mean(wb) * np.linalg.inv(A.T @ A)[1, 1]))
    except np.linalg.LinAlgError:
        return const, 0.0
    if b <= 0 or a <= 0 or b < 3.0 * se_b:
        return const, 0.0
    return float(a), float(b)


#: the incidence term's secant is capped here (80 deg): beyond it a voxel's normal, and the model, are guesses
MAX_SECANT = 1.0 / np.cos(np.radians(80.0))


#: the incidence slope counts when it exceeds this many of its standard errors
INCIDENCE_SIGNIFICANCE = 3.0


def _incidence_model(x: np.ndarray, r: np.ndarray, sig: np.ndarray) -> float:
    """The incidence coefficient c of ``sigma = (a + b r) (1 + c x)`` (``x = 1 / cos i - 1``, the secant
    excess) from the planar voxels' estimates ``sig`` at their ranges ``r``: the model is linear in
    ``(a, b, a c, b c)``, fitted by iteratively reweighted least squares (Tukey's biweight at 4.685 robust
    sigmas of the residuals: the thick voxels of curvature and edges carry no weight); c = the fitted
    incidence slope over the noise at normal incidence, both at the voxels' median range, when the slope
    is positive and more than 3 of its standard errors, else 0 (no incidence term: the noise of a phase
    scanner grows at grazing incidence, a pulsed one's hardly). Within one range bin the voxels' ranges
    and incidences are mixed (near walls face the scanner, the far floor grazes): both terms are fitted
    together, not one after the other."""
    if len(x) < 40 or float(np.ptp(x)) < 0.2:
        return 0.0
    rm = float(np.median(r))
    A = np.c_[np.ones(len(x)), r - rm, x, (r - rm) * x]
    w = np.ones(len(x))
    theta = np.zeros(4)
    for _ in range(20):
        Aw = A * w[:, None]
        try:
            theta = np.linalg.solve(Aw.T @ A + 1e-12 * np.eye(4), Aw.T @ sig)
        except np.linalg.LinAlgError:
            return 0.0
        e = sig - A @ theta
        s_rob = 1.4826 * float(np.median(np.abs(e - np.median(e)))) + 1e-12
        u = e / (4.685 * s_rob)
        w_new = np.where(np.abs(u) < 1.0, (1.0 - u**2) ** 2, 0.0)
        if np.allclose(w_new, w, atol=1e-6):
            break
        w = w_new
    Aw = A * w[:, None]
    keep = w > 0
    dof = max(float(keep.sum()) - 4.0, 1.0)
    s2 = float(np.sum(w * e**2) / dof) / max(float(np.mean(w[keep])), 1e-9)
    try:
        se = float(np.sqrt(s2 * np.linalg.inv(Aw.T @ A)[2, 2]))
    except np.linalg.LinAlgError:
        return 0.0
    a0, slope = float(theta[0]), float(theta[2])
    if a0 <= 0 or slope <= 0 or slope < INCIDENCE_SIGNIFICANCE * se:
        return 0.0
    return slope / a0


def secant_excess(vc: VoxelCloud, rows: np.ndarray) -> np.ndarray:
    """``1 / cos i - 1`` of the voxels ``rows`` (their normals against the ray from the viewpoint, capped at
    :data:`MAX_SECANT`)."""
    c = vc.centroids[rows] - (np.zeros(3) if vc.viewpoint is None else vc.viewpoint)
    r = np.linalg.norm(c, axis=1)
    cos = np.abs(np.einsum("ij,ij->i", vc.normals[rows], c)) / np.maximum(r, 1e-9)
    return np.minimum(1.0 / np.maximum(cos, 1e-9), MAX_SECANT) - 1.0


def voxel_secant_excess(vc: VoxelCloud, rows: np.ndarray, cfg: NoiseConfig) -> np.ndarray:
    """``1 / cos i - 1`` (capped at :data:`MAX_SECANT`) of the voxels ``rows``: each voxel's ray against the
    normal of the finest of the levels v, 2v, 4v where the voxel (or its parent) is a plane (6 points or
    more, thin, spread in two directions: a voxel that holds one scan line of a multi-beam scan is no
    plane, its parent holding two lines is); a voxel that is none at any of them (a far floor's sparse
    points, an edge, clutter) takes the normal of the nearest voxel that is (the surface it lies on, most
    often), against its own ray."""
    had = "_coarser" in vc.__dict__
    nrm = np.full((len(rows), 3), np.nan)
    try:
        for f in (1, 2, 4):
            lvl = vc.coarsen(f)
            pr = vc.parent_rows(f)[rows] if f > 1 else rows
            e = lvl.eigenvalues[pr]
            with np.errstate(invalid="ignore", divide="ignore"):
                planar = (lvl.counts[pr] >= 6) & (e[:, 0] <= 0.1 * e[:, 1]) & (e[:, 1] >= cfg.min_spread * e[:, 2])
            todo = np.isnan(nrm[:, 0]) & planar
            nrm[todo] = lvl.normals[pr[todo]]
    finally:
        if not had:
            vc.drop_coarser()
    known = np.isfinite(nrm[:, 0])
    c = vc.centroids[rows]
    if known.any() and not known.all():
        _, j = cKDTree(c[known]).query(c[~known])
        nrm[~known] = nrm[known][j]
    elif not known.any():
        return np.zeros(len(rows))
    ray = c - (np.zeros(3) if vc.viewpoint is None else vc.viewpoint)
    cos = np.abs(np.einsum("ij,ij->i", nrm, ray)) / np.maximum(np.linalg.norm(ray, axis=1), 1e-9)
    return np.minimum(1.0 / np.maximum(cos, 1e-9), MAX_SECANT) - 1.0


def estimate_noise(vc: VoxelCloud, cfg: NoiseConfig | None = None) -> ScanNoise:
    """The range noise of a reduced scan (its voxel moments; see the module docstring). Never raises on
    bad data: too few planar voxels give the default with the reason (``fallback``).

    Per range bin (octaves, :data:`RANGE_EDGES`) the finest level with ``min_voxels / 2`` planar voxels
    there whose edge is at least 40 x their estimate gives the bin's noise (:func:`trimmed_median`);
    ``sigma_m`` is the RMS of that noise (interpolated over range between the bins, constant beyond them)
    over the scan's voxels of at least 4 points: the noise where the registration's samples are (a
    near-range floor is denser in points but not in samples)."""
    cfg = cfg or NoiseConfig()
    if vc is None or len(vc) == 0:
        return ScanNoise(cfg.default_m, fallback=True, reason="no voxels to measure the noise from")
    had_levels = "_coarser" in vc.__dict__
    levels = []
    try:
        f = 1
        while vc.voxel_size * f <= cfg.max_voxel_m * (1 + 1e-9):
            lvl = vc.coarsen(f)
            sig, r, cos = _voxel_sigmas(lvl, cfg)
            # (the noise from the voxels facing the scanner; the incidence term from all: ``wide``)
            face = cos >= cfg.min_cos_incidence
            levels.append((lvl.voxel_size, sig[face], r[face], cos[face], (sig, r, cos)))
            f *= 2
    finally:
        if not had_levels:
            vc.drop_coarser()
    need = max(cfg.min_voxels // 2, 5)
    bins = []  # (median range, noise, voxels, voxel edge)
    inc_x, inc_ratio, picked = [], [], []  # the bins' voxels: secant excess, (range, noise)
    for lo, hi in zip(RANGE_EDGES[:-1], RANGE_EDGES[1:]):
        for v, sig, r, cos, (sig_w, r_w, cos_w) in levels:
            m = (r >= lo) & (r < hi)
            if m.sum() < need:
                continue
            mode = trimmed_median(sig[m])
            if v >= MIN_VOXEL_SIGMAS * mode:
                bins.append((float(np.median(r[m])), mode, int(m.sum()), v))
                mw = (r_w >= lo) & (r_w < hi)
                inc_x.append(1.0 / cos_w[mw] - 1.0)
                inc_ratio.append((r_w[mw], sig_w[mw]))
                picked.append((sig[m], 1.0 / cos[m] - 1.0))
                break
    # the incidence term: where the bins' voxels' noise grows with their secant, the bins' noise is taken at
    # normal incidence (each voxel's estimate divided by its incidence factor) and the factor is applied
    # again per voxel below
    c_inc = (
        _incidence_model(
            np.concatenate(inc_x), np.concatenate([t[0] for t in inc_ratio]), np.concatenate([t[1] for t in inc_ratio])
        )
        if inc_x
        else 0.0
    )
    if c_inc > 0:
        bins = [
            (rm, trimmed_median(sg / (1.0 + c_inc * xx)), nv, v)
            for (rm, _, nv, v), (sg, xx) in zip(bins, picked, strict=True)
        ]
    support = sum(b[2] for b in bins)
    if support < cfg.min_voxels:
        best = max(levels, key=lambda t: len(t[1]), default=None)
        n_best = 0 if best is None else len(best[1])
        if best is not None and n_best >= cfg.min_voxels:
            # every level thinner than 40 sigma: the best-supported one's estimate, a lower bound (flagged)
            v, sig, r, _, _ = best
            s = trimmed_median(sig)
            return ScanNoise(
                s,
                s,
                0.0,
                float(np.median(r)),
                n_best,
                v,
                reason=f"voxels of up to {v:.2f} m are thinner than {MIN_VOXEL_SIGMAS:.0f} x the noise: a lower bound",
            )
        return ScanNoise(
            cfg.default_m,
            n_voxels=max(support, n_best),
            fallback=True,
            reason=(
                f"too few planar voxels to measure the noise: {max(support, n_best)} (minimum {cfg.min_voxels} "
                f"with >= {cfg.min_points} points, voxels {vc.voxel_size:.2f}-{cfg.max_voxel_m:.2f} m); "
                f"the default {cfg.default_m * 1e3:.1f} mm is used"
            ),
        )
    rb, sb, wb, vb = (np.array(x, float) for x in zip(*bins))
    a, b = _range_model(rb, sb, wb)
    keep = vc.counts >= 4
    c = vc.centroids[keep] - (np.zeros(3) if vc.viewpoint is None else vc.viewpoint)
    r_all = np.linalg.norm(c, axis=1)
    sig_r = np.interp(r_all, rb, sb) if len(r_all) else sb
    if c_inc > 0 and len(r_all):
        # the median of the model over the scan's points, each voxel at its range and incidence: with the
        # incidence term the voxels' noise spreads over up to 1 + 4.8 c, and an RMS over the voxels would be
        # the grazing floor's
        rows = np.flatnonzero(keep)
        base = a + b * r_all if b > 0 else sig_r
        sigma = weighted_median(base * (1.0 + c_inc * voxel_secant_excess(vc, rows, cfg)), vc.counts[rows])
    else:
        sigma = float(np.sqrt(np.mean(sig_r**2)))
    return ScanNoise(
        sigma,
        a,
        b,
        float(np.median(r_all)) if len(r_all) else float(np.median(rb)),
        support,
        float(vb.min()),
        c=c_inc,
    )


def point_spacing(
    points: np.ndarray,
    grid_shape: tuple[int, int] | None = None,
    cfg: NoiseConfig | None = None,
    seed: int = 0,
    keep: np.ndarray | None = None,
) -> tuple[float, tuple[float, float], str]:
    """(median spacing m, angular step (deg) along rows and columns, method) of a scan in its own frame.

    Organised (``grid_shape`` = (rows, cols) with rows x cols points, row-major): the median angle
    between the rays of neighbouring valid points along a row and along a column, and the spacing as
    that angle x the median range. Otherwise the median nearest-neighbour distance of 2000 random points
    (a random subset above ``max_points_nn``, the distance scaled by sqrt(subset / points)) and the
    angular step as the median of distance / range. ``keep``: a mask of the points to use (the filters'
    kept points; the grid path sets the others invalid)."""
    cfg = cfg or NoiseConfig()
    pts = np.asarray(points).reshape(-1, 3)
    if keep is not None and grid_shape is not None and grid_shape[0] * grid_shape[1] == len(pts):
        pts = np.where(np.asarray(keep)[:, None], pts, np.nan).astype(np.float64)
    elif keep is not None:
        idx = np.flatnonzero(keep)
        if len(idx) > cfg.max_points_nn:
            rng = np.random.default_rng(seed)
            scale_keep = float(np.sqrt(cfg.max_points_nn / len(idx)))
            idx = np.sort(rng.choice(idx, cfg.max_points_nn, replace=False))
            d, steps, how = point_spacing(pts[idx], None, cfg, seed)
            return d * scale_keep, tuple(x * scale_keep for x in steps), how
        pts = pts[idx]
    pts = np.asarray(pts, dtype=np.float64)
    nan2 = (float("nan"), float("nan"))
    if grid_shape is not None and grid_shape[0] * grid_shape[1] == len(pts) and min(grid_shape) > 1:
        P = pts.reshape(grid_shape[0], grid_shape[1], 3)
        r = np.linalg.norm(P, axis=2)
        with np.errstate(invalid="ignore", divide="ignore"):
            U = P / r[..., None]
        steps = []
        for axis in (1, 0):
            a, b = (U[:, :-1], U[:, 1:]) if axis == 1 else (U[:-1], U[1:])
            dot = np.clip(np.einsum("...k,...k->...", a, b), -1.0, 1.0)
            ang = np.degrees(np.arccos(dot[np.isfinite(dot)]))
            ang = ang[ang > 0]
            steps.append(float(np.median(ang)) if len(ang) else float("nan"))
        rv = r[np.isfinite(r) & (r > 0)]
        if len(rv) and all(np.isfinite(steps)):
            return float(np.radians(np.mean(steps)) * np.median(rv)), (steps[0], steps[1]), "grid"
    ok = np.all(np.isfinite(pts), axis=1)
    pts = pts[ok]
    n = len(pts)
    if n < 10:
        return float("nan"), nan2, "none"
    rng = np.random.default_rng(seed)
    scale = 1.0
    if n > cfg.max_points_nn:
        pts = pts[rng.choice(n, cfg.max_points_nn, replace=False)]
        scale = float(np.sqrt(cfg.max_points_nn / n))
    tree = cKDTree(pts)
    q = pts[rng.choice(len(pts), min(2000, len(pts)), replace=False)]
    d, _ = tree.query(q, k=2)
    d = d[:, 1] * scale
    r = np.linalg.norm(q, axis=1)
    good = (d > 0) & (r > 0)
    if not good.any():
        return float("nan"), nan2, "none"
    step = float(np.degrees(np.median(d[good] / r[good])))
    return float(np.median(d[good])), (step, step), "nearest neighbour"


def pair_noise(sigma_a: float, sigma_b: float, floor_m: float | None = None) -> float:
    """The noise of a pair of scans as the ICP's thresholds read it: they model the difference of two
    scans of ``noise_m`` each (variance 2 noise_m^2), and the difference of two scans of sigma_a and
    sigma_b has variance sigma_a^2 + sigma_b^2, so the equivalent common noise is the quadratic mean
    ``sqrt((sigma_a^2 + sigma_b^2) / 2)`` (the noise itself for two scans of one scanner), at least
    ``floor_m`` (default :attr:`NoiseConfig.floor_m`)."""
    floor = NoiseConfig.floor_m if floor_m is None else floor_m
    return max(float(np.sqrt(0.5 * (sigma_a**2 + sigma_b**2))), float(floor))


def configured_note(configured: float, measured: float, factor: float = 3.0) -> str | None:
    """A note when a configured ``icp.noise_m`` is more than ``factor`` from the measured noise."""
    if configured <= 0 or measured <= 0:
        return None
    ratio = configured / measured
    if ratio > factor or ratio < 1.0 / factor:
        return (
            f"configured noise {configured * 1e3:.2f} mm is {ratio:.2g} x the measured {measured * 1e3:.2f} mm "
            "(icp.noise_m overrides the measurement: remove it to use the scans' own noise)"
        )
    return None
