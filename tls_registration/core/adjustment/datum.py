"""The datum of the block adjustment: the datum defect of every connected component and the constraints that
remove it.

Components: the free unknowns linked by observations between two of them (a registration between two free
scans, a target observed in a free scan); fixed scans and errorless control points anchor a component but
do not link.  For each component, ``G`` holds its 6 rigid motions (about its centroid; a target moves with
the translation and the lever arm of the rotation only); the datum defect is the null space of ``A G``
(singular values of ``(A G)^T (A G)`` below ``1e-13 max(diag N)``), ``H = G V_null`` (u x d).

Constraints.  The normal matrix is regularised with minimal constraints: ``d`` pivot parameters of one scan
of the component (QR with column pivoting of that scan's rows of ``H``; with the 'levelled' datum the datum
scan, whose roll and pitch stay free when the inclinations determine them) get the weight ``mean(diag N)``.
The step is then S-transformed to the datum ``E``:

    dx_S = S dx,    S = I - H (E^T H)^-1 E^T,

with ``E`` the pivot unit vectors (minimal constraints: ``E^T dx_S = 0``) or, for the 'free' datum, ``H``
over the scan poses (inner constraints: the minimum-norm solution over the poses).  The covariances are
transformed with the same ``S`` (:mod:`.marginals`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from tls_registration.core.transforms import skew_batch

__all__ = ["DatumConstraints", "components", "datum_report", "null_space", "rigid_basis"]

_METHODS = {
    "first": "first scan fixed (plus frozen scans)",
    "free": "free network: inner constraints over the scan poses "
    "(minimum-norm solution, pseudo-inverse in the datum defect)",
    "control": "datum by GNSS / control points (plus frozen scans)",
    "levelled": "levelled first scan: its position and heading fixed by minimal "
    "constraints, its roll and pitch estimated from all inclinometer "
    "observations",
}


def components(
    active: list, blocks_scan: dict, blocks_tgt: dict, nblk: int, blocks_frame: dict | None = None
) -> tuple[np.ndarray, int]:
    """Connected components of the free unknowns (union-find over the observations that link two free
    blocks; a control point in the site frame links its target to the transform to that frame): the
    component of every block and their number."""
    blocks_frame = blocks_frame or {}
    parent = list(range(nblk))

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for o in active:
        bl = []
        if o.kind == "registration":
            bl = [blocks_scan.get(o.i), blocks_scan.get(o.j)]
        elif o.kind == "target":
            bl = [blocks_scan.get(o.scan), blocks_tgt.get(o.target)]
        elif o.kind == "control" and o.frame is not None:
            bl = [blocks_tgt.get(o.target), blocks_frame.get(o.frame)]
        elif o.kind == "pose_prior":  # the joint prior of a local adjustment links its scans
            bl = [blocks_scan.get(k) for k in o.keys] + [blocks_tgt.get(p) for p in o.params]
        bl = [b for b in bl if b is not None]
        for b in bl[1:]:
            ra, rb = find(bl[0]), find(b)
            if ra != rb:
                parent[ra] = rb
    roots = {}
    comp_of_block = np.array([roots.setdefault(find(b), len(roots)) for b in range(nblk)], int)
    return comp_of_block, len(roots)


def rigid_basis(
    poses: dict,
    targets: dict,
    blocks_scan: dict,
    blocks_tgt: dict,
    comp_of_block: np.ndarray,
    ncomp: int,
    nblk: int,
    frames: dict | None = None,
    blocks_frame: dict | None = None,
) -> np.ndarray:
    """G (6*nblk x 6*ncomp): the 6 rigid motions of each component (about its centroid), normalised.

    A levelled transform to the site frame in the component (``frames``: key -> (t, kappa),
    observations.py ``SiteFrame``, ``X_site = Rz(kappa) X + t``) follows the motions it can take up, so
    that the site coordinates stay where they are: a translation ``d`` of the project frame by
    ``dt = -Rz d``, a rotation ``theta`` about the vertical through the centroid ``c`` by
    ``dkappa = -theta``, ``dt = theta Rz (e_z x c)``; a tilt it cannot follow (its rows 0): the control
    points in the site frame then hold the tilt with the inclinometers, and the motions the transform
    follows stay the datum defect of the project frame (the datum scan's minimal constraints)."""
    # one row block per scan and target (vectorised: this runs at every Gauss-Newton step of every solve)
    bs = np.fromiter(blocks_scan.values(), int, len(blocks_scan))
    bt = np.fromiter(blocks_tgt.values(), int, len(blocks_tgt))
    P = np.zeros((len(bs) + len(bt), 3))
    if len(bs):
        P[: len(bs)] = np.stack([poses[k][:3, 3] for k in blocks_scan])
    if len(bt):
        P[len(bs) :] = np.stack([np.asarray(targets[c], float)[:3] for c in blocks_tgt])
    blocks = np.concatenate([bs, bt])
    comp = comp_of_block[blocks] if len(blocks) else np.zeros(0, int)
    cent = np.zeros((ncomp, 3))
    np.add.at(cent, comp, P)
    cnt = np.bincount(comp, minlength=ncomp)[:ncomp]
    cent /= np.maximum(cnt, 1)[:, None]
    G = np.zeros((nblk * 6, ncomp * 6))
    M = np.zeros((len(blocks), 6, 6))
    M[:, :3, :3] = np.eye(3)
    M[:, :3, 3:] = -skew_batch(P - cent[comp])
    M[: len(bs), 3:, 3:] = np.eye(3)  # a target moves with the translation and the lever arm only
    r = blocks[:, None] * 6 + np.arange(6)
    c6 = comp[:, None] * 6 + np.arange(6)
    G[r[:, :, None], c6[:, None, :]] = M
    for key, b in (blocks_frame or {}).items():
        c = comp_of_block[b]
        k = float(np.asarray(frames[key], float)[3])
        Rz = np.array([[np.cos(k), -np.sin(k), 0.0], [np.sin(k), np.cos(k), 0.0], [0.0, 0.0, 1.0]])
        M = np.zeros((6, 6))
        M[:3, :3] = -Rz
        M[:3, 5] = Rz @ np.array([-cent[c, 1], cent[c, 0], 0.0])
        M[3, 5] = -1.0
        G[b * 6 : b * 6 + 6, c * 6 : c * 6 + 6] = M
    for c in range(ncomp):
        Gc = G[:, c * 6 : c * 6 + 6]
        nrm = np.linalg.norm(Gc, axis=0)
        G[:, c * 6 : c * 6 + 6] = Gc / np.where(nrm > 0, nrm, 1.0)
    return G


def null_space(
    A, G: np.ndarray, comp_of_block: np.ndarray, ncomp: int, blocks_scan: dict, diagN: np.ndarray, kind: str, datum_scan
) -> tuple[np.ndarray | None, list, list]:
    """Datum defect per component: H (u x D) basis of null(A) within the rigid motions, the pivot
    parameters that remove it (minimal constraints) and one info dict per component with a defect."""
    AG = A @ G
    thr = 1e-13 * max(float(diagN.max()) if diagN.size else 1.0, 1.0)
    Hs, piv, info = [], [], []
    first_block = {}
    if kind == "levelled" and datum_scan in blocks_scan:
        # the datum scan carries the minimal constraints of its component (position and heading;
        # with inclinometers its roll and pitch stay free)
        first_block[comp_of_block[blocks_scan[datum_scan]]] = blocks_scan[datum_scan]
    for b in blocks_scan.values():
        first_block.setdefault(comp_of_block[b], b)
    for c in range(ncomp):
        M = AG[:, c * 6 : c * 6 + 6]
        Gc = G[:, c * 6 : c * 6 + 6]
        if not np.any(Gc):
            continue
        _, s, Vt = np.linalg.svd(np.asarray(M.T @ M), hermitian=True)
        null = s < thr
        dfc = int(null.sum())
        if dfc == 0:
            continue
        H = Gc @ Vt[null].T  # (u, d)
        b0 = first_block.get(c)
        if b0 is None:
            b0 = int(np.nonzero(np.any(Gc != 0, axis=1))[0][0] // 6)
        Hb = H[b0 * 6 : b0 * 6 + 6]  # (6, d)
        _, _, pv = sla.qr(Hb.T, pivoting=True)
        piv.extend(int(b0 * 6 + p) for p in pv[:dfc])
        Hs.append(H)
        info.append({"component": c, "defect": dfc, "pivot_block": b0})
    if not Hs:
        return None, [], info
    H = np.concatenate(Hs, axis=1)
    return H, piv, info


@dataclass
class DatumConstraints:
    """The datum of one solve with a defect: ``H`` (u x d) the defect's basis, ``piv`` the pivot parameters
    of the minimal constraints, ``E`` (u x d) the datum's constraint directions and ``Wd = (E^T H)^-1``;
    ``S = I - H Wd E^T`` (module docstring)."""

    H: np.ndarray
    piv: list
    E: np.ndarray
    Wd: np.ndarray

    @classmethod
    def of(cls, H: np.ndarray, piv: list, blocks_tgt: dict, kind: str) -> DatumConstraints:
        if kind == "free":
            E = H.copy()  # inner constraints over the scan poses only
            for b in blocks_tgt.values():
                E[b * 6 : b * 6 + 6] = 0.0
        else:
            E = np.zeros_like(H)  # minimal constraints on the pivot parameters
            for c, p in enumerate(piv):
                E[p, c] = 1.0
        return cls(H, piv, E, np.linalg.inv(E.T @ H))

    def project(self, dx: np.ndarray) -> np.ndarray:
        """``S dx``: the step in the datum."""
        return dx - self.H @ (self.Wd @ (self.E.T @ dx))


def datum_report(
    kind: str,
    datum_scan,
    fixed: set,
    dscan,
    dinfo: list,
    has_defect: bool,
    blocks_scan: dict,
    comp_of_block: np.ndarray,
) -> tuple[dict, list, list]:
    """The datum record of a solve, with the warning and the scans 'not connected to the datum' when a
    component's defect is left to the minimal constraints (every datum but 'free').  ``datum_scan``: the
    configured datum scan, ``dscan``: the scan the 'first' datum fixed (or None)."""
    warnings, unconnected = [], []
    datum = {
        "kind": kind,
        "fixed_scans": sorted(map(str, fixed)),
        "datum_scan": dscan,
        "defects": dinfo,
        "method": _METHODS[kind],
    }
    if has_defect and kind == "levelled" and datum_scan in blocks_scan:
        dcomp = comp_of_block[blocks_scan[datum_scan]]
        datum["datum_scan"] = datum_scan
        datum["datum_components"] = [d for d in dinfo if d["component"] == dcomp]
        dinfo_left = [d for d in dinfo if d["component"] != dcomp]
    else:
        dinfo_left = dinfo
    if has_defect and dinfo_left and kind != "free":
        tot = sum(d["defect"] for d in dinfo_left)
        warnings.append(
            f"datum defect of {tot} not fixed by the '{kind}' datum "
            f"({len(dinfo_left)} component(s) not connected to the datum); removed by "
            "minimal constraints on one scan per component"
        )
        for d in dinfo_left:
            comp_scans = [k for k, b in blocks_scan.items() if comp_of_block[b] == d["component"]]
            pivot = next((k for k, b in blocks_scan.items() if b == d["pivot_block"]), None)
            for k in comp_scans:
                unconnected.append(
                    {
                        "scan": k,
                        "reason": f"not connected to the datum (component with "
                        f"defect {d['defect']}, minimal constraints)",
                        # the scan whose pose the minimal constraints hold: the component sits where it is
                        "pivot_scan": pivot,
                        "component_scans": comp_scans,
                    }
                )
    return datum, warnings, unconnected
