"""Correspondences of the source samples with the target planes: nearest plane centroids (kept
between iterations by :class:`NearestCache`), the robust weights, the informative normals, and the
final correspondences at a solution (:class:`FinalFit`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .. import parallel
from .config import ICPConfig
from .planes import PlaneLevel, Samples


@dataclass
class Correspondences:
    """The matches of every sample at one pose (arrays over all samples; valid where ``ok``)."""

    ok: np.ndarray  # (n,) matched: a plane within the distance, normals agreeing
    q: np.ndarray  # (n, 3) the samples at the pose, target frame
    r: np.ndarray  # (n,) point-to-plane residuals n . (q - c)
    w: np.ndarray  # (n,) robust weights (0 where not ok)
    nt: np.ndarray  # (n, 3) the matched target planes' normals
    k: float  # the robust kernel's scale (m)
    z: np.ndarray | None = None  # residuals scaled to the median sample noise (r for most samples)
    j: np.ndarray | None = None  # index of each sample's target plane (valid where ok)
    scale: np.ndarray | None = None  # z / r
    t: np.ndarray | None = None  # the pose's translation: the source origin in the target frame


def nearest(tree: cKDTree, q: np.ndarray, dmax: float, k: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` nearest neighbours of every row of ``q`` within ``dmax`` (distance inf and index n
    beyond): the two halves on the two threads of :mod:`parallel` (a query with ``workers=-1`` starts
    and joins new threads every call, which on the ICP's sample counts costs about as much as the search)."""
    n = len(q)
    if n < 2048 or parallel.WORKERS < 2:
        return tree.query(q, k=k, distance_upper_bound=dmax)
    parts = parallel.run(
        lambda a, b: tree.query(q[a:b], k=k, distance_upper_bound=dmax), parallel.spans(n, (n + 1) // 2)
    )
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])


class NearestCache:
    """Nearest plane centroid of every sample of one sample set in one plane level, kept between the
    Gauss-Newton iterations: the same answers as a k-d tree query at every iteration (up to exact
    ties), at a fraction of the cost once the pose moves little.

    A query (two nearest within ``dub``) remembers, per sample, the query position q0, its nearest
    centroid j and a lower bound ``lb`` on the distance from q0 of every other centroid (the second
    distance, or ``dub`` when there is none; for a sample without any centroid within ``dub``, a bound
    on all of them).  A sample now at q, ``delta = |q - q0|`` away, still has j as its nearest when
    ``|q - c_j| <= lb - delta`` (triangle inequality: every other centroid is at least ``lb - delta``
    away from q), and still has none within ``dmax`` when ``dmax <= lb - delta``.  The samples for which
    this does not hold are queried again.  ``dub`` is the first (largest) search distance of the
    stage; a larger one queries everything again."""

    #: safety margin (m) on the reuse test: a sample this close to a tie is queried again
    EPS = 1e-9

    def __init__(self, L: PlaneLevel):
        self.L = L
        self.dub = -1.0
        self.q0 = self.j = self.lb = self.has = None

    def _query(self, q: np.ndarray):
        d, j = nearest(self.L.tree, q, self.dub, k=2)
        has = np.isfinite(d[:, 0])
        lb = np.where(np.isfinite(d[:, 1]), d[:, 1], self.dub)
        lb = np.where(has, lb, self.dub)
        return d[:, 0], np.where(has, j[:, 0], 0), lb, has

    def query(self, q: np.ndarray, dmax: float) -> tuple[np.ndarray, np.ndarray]:
        """(distance, index) of the nearest centroid within ``dmax`` of every row of ``q`` (inf and
        n_centroids beyond), as ``tree.query(q, k=1, distance_upper_bound=dmax)``."""
        n_c = len(self.L.centroids)
        if self.q0 is None or dmax > self.dub or len(q) != len(self.q0):
            self.dub = float(dmax)
            d1, self.j, self.lb, self.has = self._query(q)
            self.q0 = q.copy()
        else:
            dq0 = q - self.q0
            delta = np.sqrt(np.einsum("ij,ij->i", dq0, dq0))
            dq = q - np.take(self.L.centroids, self.j, axis=0)
            d1 = np.sqrt(np.einsum("ij,ij->i", dq, dq))
            lim = self.lb - delta - self.EPS
            again = np.where(self.has, d1 > lim, dmax > lim)
            if again.any():
                ia = np.flatnonzero(again)
                da, ja, lba, hasa = self._query(q[ia])
                d1[ia] = da
                self.j[ia], self.lb[ia], self.has[ia] = ja, lba, hasa
                self.q0[ia] = q[ia]
        ok = self.has & (d1 < dmax)
        return np.where(ok, d1, np.inf), np.where(ok, self.j, n_c)


def median(a: np.ndarray) -> float:
    """``np.median(a)`` of a non-empty 1-D float array without NaNs, the same value: one selection at
    the upper middle and the maximum below it (cheaper than the partition at two ranks that
    ``np.median`` makes)."""
    h = len(a) // 2
    part = np.partition(a, h)
    if len(a) % 2:
        return float(part[h])
    return float(np.mean([part[:h].max(), part[h]]))


def correspond(
    S: Samples, L: PlaneLevel, T: np.ndarray, dmax: float, cfg: ICPConfig, k_prev: float | None
) -> Correspondences:
    """The correspondences of the samples ``S`` at pose ``T`` with the planes of level ``L``: the nearest
    plane centroid within ``dmax`` (:class:`NearestCache`), kept where the oriented normals agree
    (``normal_cos_min``) and the residual is within ``dmax``; the residuals scaled to the median match
    noise; the Geman-McClure weights with the kernel ``k = kernel_sigmas x 1.4826 MAD`` (at least half
    the noise, and at least half of ``k_prev``: the kernel shrinks at most by half per iteration)."""
    # (np.take: a row gather of an (n, 3) array, cheaper than fancy indexing, the same values;
    # R.T contiguous: the product's faster kernel, the same values)
    R, t = T[:3, :3], T[:3, 3]
    q = S.p @ np.ascontiguousarray(R.T) + t
    nn = S.nn.get(id(L))
    if nn is None or nn.L is not L:
        nn = S.nn[id(L)] = NearestCache(L)
    d, j = nn.query(q, dmax)
    ok = np.isfinite(d)
    jj = np.where(ok, j, 0)
    nt = np.take(L.normals, jj, axis=0)
    r = np.einsum("ij,ij->i", nt, q - np.take(L.centroids, jj, axis=0))
    ns = S.n @ np.ascontiguousarray(R.T)
    # oriented normals (towards each scanner): the two faces of a thin wall never match
    ok &= np.einsum("ij,ij->i", nt, ns) >= cfg.normal_cos_min
    ok &= np.abs(r) <= dmax
    # per-correspondence noise (source centroid + target plane along the normal): a sample noisier
    # than the median (a single far point, e.g. on a corridor's end wall 20 m away) is scaled down
    # to the median's noise, so the robust kernel - set by the MAD of the dense majority - does not
    # discard it as an outlier, and it is weighted by 1/sigma^2 instead
    scale = np.ones(len(r))
    if S.s is not None and L.sigmas is not None and ok.sum() >= 6:
        sig = np.sqrt(S.s**2 + np.take(L.sigmas, jj) ** 2)
        sig_med = median(sig[ok])
        scale = sig_med / np.maximum(sig, sig_med)
    z = r * scale
    if ok.sum() >= 6:
        ro = z[ok]
        mad = 1.4826 * median(np.abs(ro - median(ro)))
        k = max(cfg.kernel_sigmas * mad, 0.5 * cfg.noise_m)
        if k_prev is not None:
            k = max(k, 0.5 * k_prev)  # anneal: shrink at most by 2 per iteration
    else:
        k = dmax
    w = np.where(ok, (k * k / (k * k + z * z)) ** 2 * scale**2, 0.0)
    return Correspondences(ok, q, r, w, nt, k, z, jj, scale, t.copy())


#: a plane whose normal makes |cos| below this with a weakly determined translation direction u
#: (i.e. is within ~75 deg of parallel to u's plane) carries no usable information along u
GRAZING_COS = 0.25


def informative_normals(
    nt: np.ndarray, w: np.ndarray, inl: np.ndarray | None = None, min_support: int = 0
) -> tuple[np.ndarray, list[np.ndarray]]:
    """The translation Jacobian rows (normals) with the *spurious* information removed.

    Along a weakly determined translation direction u (a corridor's axis) the information
    ``sum w (n.u)^2`` of the many planes parallel to u (the long walls, floor and ceiling) comes only
    out of the noise of their normals (a few-point voxel at grazing incidence, an ancestor's normal) and
    out of the small tilts between source and target voxels - and their residuals are biased along u
    (the voxel centroids of a grazing wall shift with the sampling pattern).  Together they pull the
    solution along u and claim a sigma there that they do not have.  So for each of the two least
    informed translation directions u: if less than half of its information comes from planes that
    face it (``|n.u| >= GRAZING_COS``, the end walls), the u-component of the other planes' normals is
    dropped.  Then only the planes that really see
    u move the solution along u and count in its covariance; with none, u stays undetermined (its
    start value, or the prior when one is given).  Returns the cleaned normals and the directions u
    that were cleaned.

    With ``min_support``: a direction u faced by fewer than that many inlier planes (``|n.u| >= 0.5``;
    e.g. no end wall matched, or a handful of odd voxels on clutter) is taken out of all normals:
    the data do not determine it, and a few wrong matches must not move the solution along it (a
    coarse stage can slide far on a handful of such correspondences)."""
    if len(nt) < 6:
        return nt, []
    out = nt
    cleaned = []
    Htt = (out * w[:, None]).T @ out
    _, V = np.linalg.eigh(Htt)
    for i in range(2):
        u = V[:, i]
        a = out @ u
        if min_support and inl is not None and int(np.sum(inl & (np.abs(a) >= 0.5))) < min_support:
            out = out - np.outer(a, u)
            cleaned.append(u)
            continue
        graz = np.abs(a) < GRAZING_COS
        waa = w * a * a
        raw = float(np.sum(waa))
        clean = float(np.sum(waa[~graz]))
        if raw > 0 and clean < 0.5 * raw:
            out = out - np.outer(np.where(graz, a, 0.0), u)
            cleaned.append(u)
    return out, cleaned


#: a plane whose normal is within ~14.5 deg of a rotation axis u (``|n x u|`` below this) carries no
#: usable information about the rotation about u (a floor about the vertical): its arm ``n . (u x p)`` is
#: the noise of its normal
AXIAL_SIN = GRAZING_COS


def informative_arms(
    J_rot: np.ndarray, nt: np.ndarray, w: np.ndarray, inl: np.ndarray | None = None, min_support: int = 0
) -> tuple[np.ndarray, list[np.ndarray]]:
    """The rotation Jacobian rows ``(R p) x n`` with the *spurious* information removed: the rotation
    counterpart of :func:`informative_normals`.

    About a rotation axis u the row of a plane is ``u . (R p x n) = n . (u x R p)``: zero for a plane
    whose normal is parallel to u (a floor or a ceiling about the vertical), whatever its lever. A
    few-point voxel's normal is tilted by its noise (a strip at the rim of the scanner's blind cone under
    its tripod, a far sparse floor), and a floor of hundreds of such voxels then claims a heading it does
    not have; worse, their residuals (the tilt times the offset between the sample and the plane's
    centroid) pull the heading: at 30,000 rays in the large hall's gate the fine ICP walked 4-30 deg of
    yaw away from the true pose with a stated 0.4-0.7 deg. So for the least informed rotation axis u: if
    less than half of its information comes from planes whose normals are away from u (``|n x u| >=``
    :data:`AXIAL_SIN`, the walls for a heading), the u-component of the other planes' rows is dropped;
    with ``min_support``, an axis u that fewer than that many inlier planes with ``|n x u| >= 0.5`` see is
    taken out of all rows (the data do not determine it; with a prior, the prior holds it). Returns the
    cleaned rows and the axes taken out entirely (as 6-vectors ``(0, 0, 0, u)``, the solver's and the
    covariance's prior directions)."""
    if len(J_rot) < 6:
        return J_rot, []
    Hrr = (J_rot * w[:, None]).T @ J_rot
    _, V = np.linalg.eigh(Hrr)
    u = V[:, 0]
    sin = np.linalg.norm(np.cross(nt, u), axis=1)
    a = J_rot @ u
    if min_support and inl is not None and int(np.sum(inl & (sin >= 0.5))) < min_support:
        return J_rot - np.outer(a, u), [np.r_[np.zeros(3), u]]
    axial = sin < AXIAL_SIN
    waa = w * a * a
    raw = float(np.sum(waa))
    if raw > 0 and float(np.sum(waa[~axial])) < 0.5 * raw:
        return J_rot - np.outer(np.where(axial, a, 0.0), u), []
    return J_rot, []


@dataclass
class FinalFit:
    """The correspondences at the solution, with what the covariance and the acceptance tests take
    of them.  The arrays r, w, J, inl are over the matched samples (``c.ok``)."""

    c: Correspondences
    H: np.ndarray  # 6x6 normal matrix J^T W J
    J: np.ndarray  # (n_corr, 6) Jacobian rows (informative normals, rotation arms R p x n)
    # directions without support (translations: 3-vectors; rotation axes: (0, 0, 0, u)): taken out of J,
    # the prior's there
    dirs: list
    r: np.ndarray  # residuals
    w: np.ndarray  # weights
    inl: np.ndarray  # inliers: |z| <= 3 k
    n_samples: int
    dmax: float  # the final correspondence distance (m)
    area: np.ndarray | None = None  # (n_samples,) the surface area each source sample stands for

    @property
    def ok(self) -> np.ndarray:
        return self.c.ok

    @property
    def n_corr(self) -> int:
        return int(self.c.ok.sum())

    @property
    def overlap(self) -> float:
        """Matched inliers over all source samples."""
        return float(self.inl.sum()) / max(self.n_samples, 1)

    @property
    def area_overlap(self) -> float:
        """The surface area the matched inliers stand for over that of all source samples (the samples'
        ``area``, :func:`~.planes.area_weights`); nan without the weights.  Counted by voxel, the source's
        near surfaces dominate (many full voxels per square metre), which the other scanner, set up
        metres away, sees sparsely: at 50,000 rays two setups 7 m apart in a 2 m corridor share 5 % of the
        source's voxels and 17 % of the surface they stand for."""
        if self.area is None or len(self.area) != self.n_samples:
            return float("nan")
        tot = float(np.sum(self.area))
        if not tot > 0.0:
            return float("nan")
        matched = np.flatnonzero(self.c.ok)[self.inl]
        return float(np.sum(self.area[matched])) / tot

    @property
    def rms(self) -> float:
        """RMS of the inliers' residuals scaled to the median sample noise (a far single point counts as
        noisy as a dense near voxel would be: the test is about the fit, not about the range mix)."""
        return float(np.sqrt(np.mean(self.c.z[self.ok][self.inl] ** 2))) if self.inl.any() else float("nan")

    @property
    def q_matched(self) -> np.ndarray:
        """Target-frame positions of the inliers (of all matches when there are 6 or fewer inliers): the
        lever arm and the effective count are taken over them."""
        return self.c.q[self.ok][self.inl] if self.inl.sum() > 6 else self.c.q[self.ok]
