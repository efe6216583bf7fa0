"""Cluster mode (guide 7.4): adjust every cluster of scans on its own, then the clusters as rigid bodies.

Inner step: each cluster with only its inner registrations, one scan held (the datum scan if it is in the
cluster, else its first), gives the inner poses ``T_A_k`` (cluster frame A).  Top step: one unknown pose
``T_P_A`` per cluster; a border registration ``(i, j, T_ij)`` between clusters A and B becomes the
registration of the cluster frames ``T_AB = T_A_i T_ij T_B_j^-1`` with the covariance carried over by
``J = J1 J2`` (:func:`tls_registration.core.transforms.adjoint_delta`), and an absolute observation of scan
``k`` becomes one of its cluster frame with the inner pose as the sensor offset.  The adjusted poses are
``T_P_k = T_P_A T_A_k``; their covariance is that of the cluster's rigid-body pose only (the inner geometry
taken as errorless - optimistic).  The stress this leaves at the cluster borders is reported as the
residuals of the border registrations, next to those of the full adjustment (all scans at once).
"""

from __future__ import annotations

import copy

import numpy as np

from tls_registration.core.transforms import adjoint_delta, delta, inv

from .block_adjustment import BlockAdjustment
from .observations import ControlCoordinates, GnssObservation, Heading, Inclination, TargetObservation
from .quality import RHO_MGON, AdjustmentResult, stationing_accuracy

__all__ = ["cluster_adjustment"]

_STATIONING_METHOD = (
    "cluster mode: covariance of the cluster's rigid-body pose only (inner geometry treated as errorless - optimistic)"
)


def cluster_adjustment(
    ba: BlockAdjustment, clusters: dict, snooping: bool = False, compare_full: bool = True
) -> AdjustmentResult:
    """Cluster mode: adjust every cluster on its own (only its inner registrations), then keep each
    cluster's inner geometry frozen (a rigid body) and adjust the clusters together with the border
    registrations and the absolute observations.  The stress this leaves at the cluster borders is reported
    as the residuals of the border registrations, next to those of the full (all scans at once) adjustment
    when ``compare_full``.  ``clusters``: cluster id -> list of scans.  ``ba`` is not modified."""
    ba.initialise(ba.active(), None)
    of = {k: c for c, ks in clusters.items() for k in ks}
    active = ba.active()
    dscan = ba.fixed_datum_scan([k for k in ba.scans if any(k in o.scans for o in active)])
    inner = _inner_solutions(ba, clusters, of, active, dscan, snooping)
    top, border = _top_network(ba, clusters, of, active, dscan, inner)
    res = top.solve(snooping=snooping)
    poses, covs = _scan_poses(top, res, clusters, inner)
    station = {k: stationing_accuracy(C, False, _STATIONING_METHOD) for k, C in covs.items()}
    full = copy.deepcopy(ba).solve(snooping=snooping) if compare_full else None
    stress = _border_stress(ba, border, poses, res, full)
    res.poses, res.pose_cov, res.stationing, res.mode = poses, covs, station, "cluster"
    res.cluster = {
        "clusters": {c: list(ks) for c, ks in clusters.items()},
        "border_registrations": border,
        "stress": stress,
        "method": "residuals v = delta(T_i^-1 T_j, T_ij) of the border registrations after the cluster "
        "adjustment (inner geometry frozen) and, for comparison, after the full adjustment",
        "full_global_test": None if full is None else full.global_test,
    }
    return res


def _inner_solutions(ba: BlockAdjustment, clusters: dict, of: dict, active: list, dscan, snooping: bool) -> dict:
    """cluster -> scan -> inner pose T_A_k (in the frame of the cluster's held scan)."""
    inner = {}
    for c, ks in clusters.items():
        sub = ba.empty_like()
        anchor = dscan if dscan in ks else ks[0]
        sub.freeze(anchor, ba.poses[anchor])
        for o in active:
            if o.kind == "registration" and of.get(o.i) == c and of.get(o.j) == c:
                sub.add_registration(o.i, o.j, o.T, o.cov, id=o.id)
        sub.solve({k: ba.poses[k] for k in ks if k in ba.poses}, snooping=snooping)
        inner[c] = {k: sub.poses.get(k, ba.poses.get(k, np.eye(4))) for k in ks}
    return inner


def _top_network(
    ba: BlockAdjustment, clusters: dict, of: dict, active: list, dscan, inner: dict
) -> tuple[BlockAdjustment, list]:
    """The adjustment of the cluster frames and the ids of the border registrations."""
    top = ba.empty_like()
    top.frames = {k: v.copy() for k, v in ba.frames.items()}
    top.set_datum(ba.datum, of.get(dscan) if ba.datum == "first" else None)
    for c in clusters:
        top.add_scan(c, np.eye(4))  # cluster frame = the frame of its inner solution
    if ba.datum == "first" and dscan in of:
        top.freeze(of[dscan], np.eye(4))
    border = []
    for o in active:
        if o.kind == "registration":
            A, B = of.get(o.i), of.get(o.j)
            if A is None or B is None or A == B:
                continue
            T_Ai, T_Bj = inner[A][o.i], inner[B][o.j]
            T_Aj = T_Ai @ o.T
            _, J2 = adjoint_delta(T_Ai, o.T)
            J1, _ = adjoint_delta(T_Aj, inv(T_Bj))
            J = J1 @ J2
            top.add_registration(A, B, T_Aj @ inv(T_Bj), J @ o.cov @ J.T, id=o.id)
            border.append(o.id)
        else:
            oc = _of_cluster_frame(o, of, inner)
            if oc is not None:
                top.add_observation(oc)
    return top, border


def _of_cluster_frame(o, of: dict, inner: dict):
    """An absolute observation of a scan as one of its cluster frame (the inner pose as the sensor offset);
    control coordinates unchanged; None for an observation of a scan in no cluster."""
    if o.kind == "control":
        return ControlCoordinates(o.id, o.target, o.X, o.cov, o.fixed, frame=o.frame)
    if o.scan not in of:
        return None
    c = of[o.scan]
    T = inner[c][o.scan]
    if o.kind == "inclination":
        return Inclination(o.id, c, o.roll, o.pitch, o.cov, T[:3, :3] @ o.R_offset)
    if o.kind == "heading":
        return Heading(o.id, c, o.yaw, o.cov, T[:3, :3] @ o.R_offset)
    if o.kind == "gnss":
        return GnssObservation(o.id, c, o.p, o.cov, T[:3, :3] @ o.antenna + T[:3, 3])
    if o.kind == "target":
        return TargetObservation(o.id, c, o.target, T[:3, :3] @ o.p + T[:3, 3], T[:3, :3] @ o.cov @ T[:3, :3].T)
    return None


def _scan_poses(top: BlockAdjustment, res: AdjustmentResult, clusters: dict, inner: dict) -> tuple[dict, dict]:
    """T_P_k = T_P_A T_A_k of every scan and the covariance of its cluster's rigid-body pose carried to it."""
    poses, covs = {}, {}
    for c, ks in clusters.items():
        T_PA = top.poses[c]
        for k in ks:
            poses[k] = T_PA @ inner[c][k]
            J1, _ = adjoint_delta(T_PA, inner[c][k])
            covs[k] = J1 @ res.pose_cov.get(c, np.zeros((6, 6))) @ J1.T
    return poses, covs


def _border_stress(ba: BlockAdjustment, border: list, poses: dict, res: AdjustmentResult, full) -> dict:
    """Per border registration: its residual after the cluster adjustment and, with ``full``, after the
    full adjustment."""
    stress = {}
    for rid in border:
        o = ba.obs[rid]
        v = delta(inv(poses[o.i]) @ poses[o.j], o.T)
        e = {
            "v_cluster": v,
            "translation_mm_cluster": float(1000 * np.linalg.norm(v[:3])),
            "rotation_mgon_cluster": float(RHO_MGON * np.linalg.norm(v[3:])),
        }
        if full is not None and rid in full.observations:
            vf = full.observations[rid].v
            e.update(
                {
                    "v_full": vf,
                    "translation_mm_full": float(1000 * np.linalg.norm(vf[:3])),
                    "rotation_mgon_full": float(RHO_MGON * np.linalg.norm(vf[3:])),
                    "w_max_full": full.observations[rid].w_max,
                }
            )
        if rid in res.observations:
            e["w_max_cluster"] = res.observations[rid].w_max
        stress[rid] = e
    return stress
