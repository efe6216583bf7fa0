"""The messages and status records of the stages' results, built in one place: the offline session
(app/session.py) records them, the nodes publish them, so the graph and `process` send the same thing
for the same result. Beside each builder is its reader, for the node that receives the message.

- prealignment: the prior relative to its predecessor (/tls/prealignment/relative), the absolute prior
  (/tls/prealignment) and the prior's status record with its values (app/priors.py ``prior_values``);
- ICP registration: one /tls/registrations pose per accepted pairwise registration, and the status
  records: the datum scan, every pairwise registration (core/registration/records.py ``pair_record``) and a
  scan that could not be registered;
- block adjustment back to the ICP stage: the network's relative poses to the latest registered scan
  (/tls/network/relative_poses) and the adjusted poses (/tls/scan_poses, built by io/outputs.py).

The network outputs after each adjustment (poses, markers, statuses, map) are io/outputs.py
``NetworkOutputs``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..core.adjustment import relative_covariances
from ..core.feedback import relative_of
from ..core.ingest import ScanIngest
from ..core.registration import pair_record
from ..core.scan import PLACED, is_scan_id, scan_id, scan_index, status_record
from ..io import messages as M
from ..io import reduced, target_cloud
from .priors import prior_values


@dataclass
class Output:
    """A message to publish / record: topic (the contract's default name), rosbags message type, message."""

    topic: str
    msgtype: str
    msg: object


def status_output(stamp_ns: int, records: list[dict]) -> Output:
    """One /tls/network/status message (diagnostic_msgs/DiagnosticArray) with these records."""
    return Output("/tls/network/status", M.DIAGNOSTIC_ARRAY, M.diagnostic_array(stamp_ns, records))


# ---------------------------------------------------------------- scan ingest
def ingest_values(res) -> dict:
    """The values of an ingested scan's status record (core/ingest.py ``IngestResult``): the filters'
    counts, the scan's measured noise and point spacing (core/noise.py ``ScanNoise.values``) and the voxel
    it was reduced at with the reason (``voxel_m``, ``voxel_reason``; under ``scene_preset: auto`` also
    ``voxel_need_m``, the finest voxel this scan's data carry, core/voxels/choice.py)."""
    vals = {**res.scan.filter_report, **(res.noise.values() if res.noise is not None else {})}
    if res.reduced is not None:
        vals["voxel_m"] = f"{res.reduced.voxel_size:.3f}"
        vals["voxel_reason"] = res.voxel_note
        if res.voxel is not None:
            vals["voxel_need_m"] = f"{res.voxel.need_m:.3f}"
    return vals


def project_voxel_of(index: int, values: dict) -> tuple[float, int] | None:
    """(project voxel m, the scan that decided it) from scan ``index``'s ingest record values (:func:`ingest_values`),
    or None: "... (the project voxel, from this scan)" names its decider, "...: the project's, from
    scan_0003" a later scan's (core/ingest.py ``ScanIngest._voxel_note``); a configured voxel names none."""
    why = str(values.get("voxel_reason", ""))
    try:
        v = float(values.get("voxel_m", ""))
    except (TypeError, ValueError):
        return None
    if why.endswith("(the project voxel, from this scan)"):
        return v, int(index)
    m = re.search(r"the project's, from (scan_\d+)", why)
    return (v, scan_index(m[1])) if m and is_scan_id(m[1]) else None


def ingest_record(res, n_in: int, stamp_ns: int, values: dict | None = None, frame: str | None = None) -> dict:
    """The scan_ingest status record of an ingested scan (core/ingest.py ``IngestResult``; ``n_in``
    points came in): 'pending: ingested ...' with the filters' counts and the measured noise and
    spacing, or 'failed' with the ingest's reason. ``values`` adds to the record's values (the node: its
    source frame and timing, chunks); ``frame`` is the source PointCloud2's frame id (an empty one is
    said in the summary)."""
    scan = res.scan
    vals = {**ingest_values(res), **(values or {})}
    if not res.ok:
        return status_record(scan.id, "failed", scan.reason, "scan_ingest", stamp_ns, vals)
    summary = ScanIngest.summary(res, n_in) + (" (empty frame_id)" if frame == "" else "")
    return status_record(scan.id, "pending", f"ingested: {summary}", "scan_ingest", stamp_ns, vals)


def ingest_outputs(res, n_in: int, stamp_ns: int, values: dict | None = None, frame: str | None = None) -> list[Output]:
    """The messages of an ingested scan: /tls/scans (the reduced scan) and /tls/targets, then
    /tls/network/status with its :func:`ingest_record`; a scan the ingest refused only the record. The
    offline session records them and the scan_ingest node publishes them."""
    record = status_output(stamp_ns, [ingest_record(res, n_in, stamp_ns, values, frame)])
    if not res.ok:
        return [record]
    scan = res.scan
    return [
        Output("/tls/scans", M.POINTCLOUD2, reduced.to_msg(stamp_ns, scan.id, res.reduced)),
        Output("/tls/targets", M.POINTCLOUD2, target_cloud.to_msg(stamp_ns, scan.id, res.targets)),
        record,
    ]


# ---------------------------------------------------------------- prealignment
def relative_prior_msg(stamp_ns: int, index: int, prior):
    """/tls/prealignment/relative: nav_msgs/Odometry, frame = the predecessor's scan id, child = the scan,
    pose T_p_b and its covariance (p's axes); the first scan (no predecessor): frame 'project' and the
    absolute prior."""
    rel = relative_of(prior)
    if rel is None:
        return M.odometry(stamp_ns, "project", scan_id(index), prior.T_project_scan, prior.covariance)
    return M.odometry(stamp_ns, scan_id(rel[0]), scan_id(index), rel[1], rel[2])


def read_relative_prior(msg):
    """(scan index, (p, T_p_b, cov_p_b) or None) of a /tls/prealignment/relative message."""
    _, frame, child, T, C = M.read_odometry(msg)
    index = scan_index(child)
    if not frame.startswith("scan_"):
        return index, None
    return index, (scan_index(frame), T, C)


def read_prior(msg) -> tuple[int, int, np.ndarray, np.ndarray]:
    """(scan index, stamp_ns, T_project_scan, covariance) of a /tls/prealignment message."""
    stamp, _, child, T, C = M.read_odometry(msg)
    return scan_index(child), stamp, T, C


def prior_note(prior) -> str:
    """The filter's notes on a prior, or the sensors it came from when it has none."""
    return "; ".join(prior.notes) if prior.notes else "sources: " + ", ".join(prior.sources or ["none"])


def prior_record(index: int, stamp_ns: int, prior) -> dict:
    """The prealignment's status record of a prior: the sensors it came from, its notes and sigmas, and
    :func:`~tls_registration.app.priors.prior_values` (project frame, GNSS fix) for the block adjustment."""
    note = prior_note(prior)
    sd = prior.sigma if hasattr(prior, "sigma") else np.sqrt(np.diag(prior.covariance))
    return status_record(
        scan_id(index),
        "pending",
        f"prior from {', '.join(prior.sources) or 'no sensor'}",
        "prealignment",
        stamp_ns,
        {
            "notes": note,
            "sigma_xyz_m": " ".join(f"{x:.4f}" for x in sd[:3]),
            "sigma_rpy_deg": " ".join(f"{np.degrees(x):.4f}" for x in sd[3:]),
            **prior_values(prior),
        },
    )


def prior_error_record(index: int, stamp_ns: int, error: Exception) -> dict:
    """The prealignment's status record of a scan whose prior could not be computed."""
    return status_record(
        scan_id(index), "failed", f"prealignment error: {type(error).__name__}: {error}", "prealignment", stamp_ns
    )


def prior_outputs(stamp_ns: int, index: int, prior) -> list[Output]:
    """What the prealignment stage sends for a scan's prior, in this order: the relative prior (the ICP
    stage's start), the absolute prior, its status record."""
    return [
        Output("/tls/prealignment/relative", M.ODOMETRY, relative_prior_msg(stamp_ns, index, prior)),
        Output(
            "/tls/prealignment",
            M.ODOMETRY,
            M.odometry(stamp_ns, "project", scan_id(index), prior.T_project_scan, prior.covariance),
        ),
        status_output(stamp_ns, [prior_record(index, stamp_ns, prior)]),
    ]


# ---------------------------------------------------------------- ICP registration
class IcpOutputs(NamedTuple):
    """What the ICP stage sends for one scan (``outputs``: the accepted registrations' poses, then one
    status message) and the pairwise records among them (``pair_records``, in ``outcome.pairs`` then
    ``outcome.retries`` order:
    what the block adjustment enters with each registration)."""

    outputs: list[Output]
    pair_records: list[dict]


def icp_outputs(index: int, outcome, stamp_ns: int) -> IcpOutputs:
    """The messages of the registration outcome of scan ``index``
    (core/registration/records.py ``RegistrationOutcome``): /tls/registrations (nav_msgs/Odometry, frame =
    scan A, child = scan B, T_a_b and its covariance) for each accepted pair, and /tls/network/status with
    the datum record (the first scan: role 'datum'),
    every pair's record and, when none was accepted, the scan's 'failed' record (role 'unregistered': a
    later scan may still connect it)."""
    sid = scan_id(index)
    records, pairs, outs = [], [], []
    if outcome.datum:
        records.append(status_record(sid, "pending", outcome.reason, "icp_registration", stamp_ns, {"role": "datum"}))
    # the pairs of this scan, then the islands re-tried against it (child = the island)
    for p in list(outcome.pairs) + list(getattr(outcome, "retries", [])):
        rec = pair_record(p, stamp_ns, getattr(outcome, "attempt", 1))
        records.append(rec)
        pairs.append(rec)
        if p.result.accepted:
            outs.append(
                Output(
                    "/tls/registrations",
                    M.ODOMETRY,
                    M.odometry(stamp_ns, scan_id(p.a), scan_id(p.b), p.result.T, p.result.covariance),
                )
            )
    if not outcome.datum and not outcome.accepted:
        records.append(
            status_record(sid, "failed", outcome.reason, "icp_registration", stamp_ns, {"role": "unregistered"})
        )
    return IcpOutputs(outs + [status_output(stamp_ns, records)], pairs)


def registration_error_record(index: int, stamp_ns: int, error: Exception) -> dict:
    """The ICP stage's status record of a scan whose registration raised: failed with the error."""
    return status_record(
        scan_id(index), "failed", f"registration error: {type(error).__name__}: {error}", "icp_registration", stamp_ns
    )


def read_registration(msg) -> tuple[int, int, np.ndarray, np.ndarray]:
    """(a, b, T_a_b, covariance) of a /tls/registrations message."""
    _, frame, child, T, C = M.read_odometry(msg)
    return scan_index(frame), scan_index(child), T, C


# ---------------------------------------------------------------- block adjustment -> the stages
def relative_pose_messages(network, stamp_ns: int, state) -> list:
    """/tls/network/relative_poses after an adjustment: for the latest registered scan p (the one the next
    prior is carried from) and every scan a placed by the adjustment, nav_msgs/Odometry frame = scan a,
    child = scan p, pose T_a^-1 T_p, covariance of it in a's axes (core.adjustment.relative_covariances).
    The ICP node composes the ICP start from these and the relative prior, as the offline Session does."""
    placed = [s for s in state.scans if s.T is not None and s.status in PLACED]
    if not placed:
        return []
    p = max(s.index for s in placed)
    covs = relative_covariances(network.solution_of(p), p, [s.index for s in placed])
    T = {s.index: s.T for s in placed}
    return [
        M.odometry(stamp_ns, scan_id(a), scan_id(p), np.linalg.inv(T[a]) @ T[p], C)
        for a, C in sorted(covs.items())
        if a in T
    ]


def read_relative_pose(msg) -> tuple[int, int, np.ndarray]:
    """(p, a, covariance) of a /tls/network/relative_poses message: the network's relative covariance of
    scan a and the latest registered scan p."""
    _, frame, child, _, C = M.read_odometry(msg)
    return scan_index(child), scan_index(frame), C


def read_scan_pose(msg) -> tuple[int, np.ndarray, np.ndarray]:
    """(scan index, T_project_scan, stationing covariance) of a /tls/scan_poses message."""
    _, _, child, T, C = M.read_odometry(msg)
    return scan_index(child), T, C
