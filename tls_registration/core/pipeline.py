"""The registration cascade composed: scan ingest -> prealignment -> ICP -> block adjustment.

:class:`Session` holds one acquisition. The offline command (:func:`process_bag`) feeds it a bag's
messages in log-time order in one process, deterministically; the nodes each run one of its stages
(``ScanIngest``, ``Prealigner``, ``RegistrationStage``, ``Network``) behind their topics.

Control points (``control_points.file``, core/control_points.py): the targets the ingest stage extracts
(core/targets.py; on the graph they travel on /tls/targets) are checked against the control points after
every adjustment (:meth:`Session.check_control_points`, which the block_adjuster node calls too).
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import prealignment
from .chunks import ChunkAssembler, ChunkError, ChunkFailure, parse_chunk_frame
from .config import ConfigError, load_params, site_reference_of
from .control_points import ControlPointCheck
from .ingest import ScanIngest
from .merged_map import MergedMap
from .network import Network, NetworkState
from .adjustment import relative_covariances
from .registration import RegistrationStage, pair_record
from .scan import Scan, scan_id, status_record
from .sensors import StillnessTracker
from .settings import Settings

INPUT_TOPICS = {
    "/scanner/points": "points", "/scanner/imu": "imu", "/scanner/mag": "mag", "/scanner/gnss": "gnss",
    "/scanner/pressure": "pressure", "/tls/manual_prealignment": "manual",
}


@dataclass
class ScanTiming:
    index: int
    ingest_s: float = 0.0
    prealign_s: float = 0.0
    icp_s: float = 0.0
    adjust_s: float = 0.0
    # CPU time of this process (all threads) in the same two stages: on a shared machine the wall time
    # follows the other processes' load; the CPU time follows the work
    icp_cpu_s: float = 0.0
    adjust_cpu_s: float = 0.0
    # the whole scan in this process, from the ingest of its message to its outputs made (incl. the
    # poses passed back to the stages and the merged map): what a scan really costs
    scan_s: float = 0.0
    scan_cpu_s: float = 0.0

    @property
    def total_s(self) -> float:
        return self.ingest_s + self.prealign_s + self.icp_s + self.adjust_s


@dataclass
class Output:
    """A message to publish / record: topic, rosbags message type, message."""
    topic: str
    msgtype: str
    msg: object


def load_priors(path: str | Path | None) -> list[dict]:
    """Manual prealignment JSON: {"scans": [{"index" or "stamp_ns", "T_project_scan", "sigma_xyz_m": [3],
    "sigma_rpy_deg": [3]}]}."""
    if not path:
        return []
    d = json.loads(Path(path).read_text())
    out = []
    for e in d.get("scans", []):
        if "index" not in e and "stamp_ns" not in e:
            raise ValueError(f"{path}: a prior needs 'index' or 'stamp_ns': {e}")
        T = np.asarray(e["T_project_scan"], float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ValueError(f"{path}: T_project_scan must be a finite 4x4 matrix")
        out.append({"index": e.get("index"), "stamp_ns": e.get("stamp_ns"), "T": T,
                    "sigma_xyz_m": list(e.get("sigma_xyz_m", [0.1, 0.1, 0.1])),
                    "sigma_rpy_deg": list(e.get("sigma_rpy_deg", [1.0, 1.0, 5.0]))})
    return out


def prior_values(prior) -> dict:
    """What the block adjustment needs of a prior beyond its pose (the key/values of the prealignment
    node's status record on /tls/network/status, next to the Odometry on /tls/prealignment): the project
    frame and, if the filter used one, the setup's averaged GNSS fix (ENU of the site reference, m) with
    its 3x3 covariance (m^2, row-major)."""
    v = {"project_frame": getattr(prior, "frame", "first_scan")}
    if getattr(prior, "roll_pitch_measured", None) is not None:
        v["roll_pitch_measured"] = "true" if prior.roll_pitch_measured else "false"
    g, C = getattr(prior, "gnss_enu", None), getattr(prior, "gnss_cov", None)
    if g is not None and C is not None:
        v["gnss_enu_m"] = " ".join(f"{x:.6f}" for x in np.asarray(g, float).ravel())
        v["gnss_cov_m2"] = " ".join(f"{x:.9e}" for x in np.asarray(C, float).ravel())
    return v


def prior_from_values(T: np.ndarray, C: np.ndarray, values: dict | None):
    """The inverse of :func:`prior_values` with the Odometry's pose: an object with ``T_project_scan``,
    ``covariance``, ``frame``, ``gnss_enu``, ``gnss_cov`` (what :meth:`Session.add_outcome` reads)."""
    v = values or {}
    out = prealignment.Prior(index=-1, stamp_ns=0, T_project_scan=np.asarray(T, float),
                             covariance=np.asarray(C, float), frame=v.get("project_frame", "first_scan"),
                             roll_pitch_measured={"true": True, "false": False}.get(v.get("roll_pitch_measured")))
    try:
        if "gnss_enu_m" in v and "gnss_cov_m2" in v:
            g = np.array([float(x) for x in v["gnss_enu_m"].split()])
            Cg = np.array([float(x) for x in v["gnss_cov_m2"].split()])
            if g.shape == (3,) and Cg.shape == (9,):
                out.gnss_enu, out.gnss_cov = g, Cg.reshape(3, 3)
    except ValueError:
        pass
    return out


class SensorFeed:
    """Decoded sensor messages (``/scanner/imu``, ``mag``, ``gnss``, ``pressure``) into the prealignment
    filter, and the IMU into the stillness tracker that finds the end of each scan's still window: one
    place for the offline command and the prealignment node."""

    def __init__(self, prealigner: prealignment.Prealigner):
        self.prealigner = prealigner
        self.stillness = StillnessTracker()

    def feed(self, kind: str, msg) -> None:
        from ..io import messages as M
        t = M.stamp_ns(msg.header)
        if kind == "imu":
            a, g = msg.linear_acceleration, msg.angular_velocity
            gyro, acc = np.array([g.x, g.y, g.z]), np.array([a.x, a.y, a.z])
            self.prealigner.add_imu(t, gyro, acc)
            self.stillness.add(t, gyro, acc)
        elif kind == "mag":
            b = msg.magnetic_field
            self.prealigner.add_mag(t, np.array([b.x, b.y, b.z]))
        elif kind == "gnss":
            self.prealigner.add_gnss(t, np.array([msg.latitude, msg.longitude, msg.altitude]),
                                     np.asarray(msg.position_covariance, float).reshape(3, 3), int(msg.status.status))
        elif kind == "pressure":
            self.prealigner.add_pressure(t, float(msg.fluid_pressure), float(msg.variance))

    def manual(self, msg) -> None:
        """/tls/manual_prealignment (PoseWithCovarianceStamped, frame id = scan id): overrides the prior
        of that scan with its own sigma. Raises ValueError for a frame id that is no scan id."""
        from ..io import messages as M
        try:
            index = int(msg.header.frame_id.rsplit("_", 1)[-1])
        except ValueError:
            raise ValueError(f"manual prealignment needs frame_id = scan id, got {msg.header.frame_id!r}") from None
        sd = np.sqrt(np.maximum(np.diag(np.asarray(msg.pose.covariance, float).reshape(6, 6)), 0.0))
        self.prealigner.set_manual_prior(index, M.pose_to_T(msg.pose.pose), sd[:3].tolist(), np.degrees(sd[3:]).tolist())

    def prior(self, index: int, stamp_ns: int):
        """The prior of a finished scan (its still window ends where the IMU first moves after it)."""
        return self.prealigner.prior_for_scan(index, stamp_ns, self.stillness.still_end(stamp_ns))


class PoseUpdates:
    """Which adjusted poses to pass on to the prealignment filter and the registration stage.

    The block adjustment re-solves the whole network after every scan, but a new scan moves only its
    neighbourhood (all of it only when a loop closes).
    Passing every pose on each time re-anchored every scan and re-processed the filter from the first
    scan: a per-scan cost growing with the campaign. A pose is passed on when it is new or moved by
    more than ``tol_m`` / ``tol_rad`` since it was last passed on (defaults: 0.1 mm, 5 urad = 0.15 mm
    at 30 m, far below the prior's and the ICP's uncertainty). /tls/scan_poses carries these poses (and
    every pose in the full snapshots, which the receivers' own PoseUpdates then pass over)."""

    def __init__(self, tol_m: float = 1e-4, tol_rad: float = 5e-6):
        self.tol_m, self.tol_rad = float(tol_m), float(tol_rad)
        self.last: dict[int, np.ndarray] = {}

    @classmethod
    def from_params(cls, params: dict | None) -> "PoseUpdates":
        """The tolerance of ``outputs.pose_tolerance_m`` / ``pose_tolerance_rad``: the block adjuster
        publishes on /tls/scan_poses the poses that moved by more than it, and the stages (offline and in
        the prealignment and ICP nodes) pass on those that moved by more than it: one tolerance for both."""
        from ..io.outputs import OutputPolicy
        policy = OutputPolicy(params)
        return cls(policy.pose_tol_m, policy.pose_tol_rad)

    def changed(self, index: int, T: np.ndarray) -> bool:
        """True (and remembered) if ``T`` is new for this scan or moved beyond the tolerance."""
        T = np.asarray(T, float)
        old = self.last.get(index)
        if old is not None:
            dR = old[:3, :3].T @ T[:3, :3]
            ang = float(np.arccos(np.clip(0.5 * (np.trace(dR) - 1.0), -1.0, 1.0)))
            if np.linalg.norm(T[:3, 3] - old[:3, 3]) <= self.tol_m and ang <= self.tol_rad:
                return False
        self.last[index] = T.copy()
        return True

    def detached(self, index: int) -> bool:
        """Scan ``index``, passed on before, is now failed in the block adjustment (its registrations
        removed as blunders): forgotten here, so that a pose it gets again is passed on. True if it had one."""
        return self.last.pop(index, None) is not None


def relative_of(prior):
    """The prior relative to its predecessor as RegistrationStage.register takes it: (p, T_p_b, cov_p_b),
    or None (the first scan, or a prior without one)."""
    p = getattr(prior, "relative_to", None)
    if p is None or getattr(prior, "T_relative", None) is None or getattr(prior, "relative_cov", None) is None:
        return None
    return int(p), np.asarray(prior.T_relative, float), np.asarray(prior.relative_cov, float)


def relative_prior_msg(stamp_ns: int, index: int, prior):
    """/tls/prealignment/relative: nav_msgs/Odometry, frame = the predecessor's scan id, child = the scan,
    pose T_p_b and its covariance (p's axes); the first scan (no predecessor): frame 'project' and the
    absolute prior."""
    from ..io import messages as M
    rel = relative_of(prior)
    if rel is None:
        return M.odometry(stamp_ns, "project", scan_id(index), prior.T_project_scan, prior.covariance)
    return M.odometry(stamp_ns, scan_id(rel[0]), scan_id(index), rel[1], rel[2])


def read_relative_prior(msg):
    """(scan index, (p, T_p_b, cov_p_b) or None) of a /tls/prealignment/relative message."""
    from ..io import messages as M
    _, frame, child, T, C = M.read_odometry(msg)
    index = int(child.split("_")[-1])
    if not frame.startswith("scan_"):
        return index, None
    return index, (int(frame.split("_")[-1]), T, C)


def relative_pose_messages(network, stamp_ns: int, state) -> list:
    """/tls/network/relative_poses after an adjustment: for the latest registered scan p (the one the next
    prior is carried from) and every scan a placed by the adjustment, nav_msgs/Odometry frame = scan a,
    child = scan p, pose T_a^-1 T_p, covariance of it in a's axes (core.adjustment.relative_covariances).
    The ICP node composes the ICP start from these and the relative prior, as the offline Session does."""
    from ..io import messages as M
    placed = [s for s in state.scans if s.T is not None and s.status in ("registered", "flagged")]
    if not placed:
        return []
    p = max(s.index for s in placed)
    covs = relative_covariances(network.ba, p, [s.index for s in placed])
    T = {s.index: s.T for s in placed}
    return [M.odometry(stamp_ns, scan_id(a), scan_id(p), np.linalg.inv(T[a]) @ T[p], C)
            for a, C in sorted(covs.items()) if a in T]


def _failed_scans(records: list[dict], stage: str | None = None) -> list[int]:
    """The scans (in record order) that a ``/tls/network/status`` snapshot reports failed, by ``stage``
    (its hardware_id) or by any stage."""
    out = []
    for r in records:
        name = str(r.get("name", ""))
        if (r.get("values", {}).get("status") == "failed" and (stage is None or r.get("hardware_id") == stage)
                and name.startswith("scan_") and name[5:].isdigit()):
            out.append(int(name[5:]))
    return out


def detached_scans(records: list[dict]) -> list[int]:
    """The scans a ``/tls/network/status`` snapshot of the block adjuster reports failed: the nodes that
    keep registered poses (prealignment, ICP) detach them as :meth:`Session._register` does offline."""
    return _failed_scans(records, "block_adjuster")


def failed_scans(records: list[dict]) -> set[int]:
    """The scans a ``/tls/network/status`` message reports failed by any stage (ingest, prealignment, ICP
    registration, block adjustment): they will get no registered pose for now, so the prealignment node
    does not wait for one before the next prior (offline the next prior comes after them too)."""
    return set(_failed_scans(records))


class PreviousScanWait:
    """The wait of a node for the previous scan's adjustment, as offline where the adjustment after scan
    k-1 comes before the prior and the registration of scan k: ready once that scan is placed (its pose
    on /tls/scan_poses), known not placed (reported failed by any stage, :func:`failed_scans`, or failed
    in this node) or after ``wait_s``. Used by the prealignment and ICP nodes."""

    def __init__(self, wait_s: float = 30.0):
        self.wait_s = float(wait_s)
        self.placed: set[int] = set()
        self.failed: set[int] = set()

    def placed_now(self, index: int) -> bool:
        """Scan ``index`` has a pose from the adjustment; True the first time."""
        new = index not in self.placed
        self.placed.add(index)
        return new

    def note_failures(self, records: list[dict]) -> bool:
        """The scans a /tls/network/status message reports failed; True if any is new."""
        new = failed_scans(records) - self.failed
        self.failed |= new
        return bool(new)

    def ready(self, prev: int | None, since: float) -> bool:
        """Whether a scan whose predecessor is ``prev`` (None: none) and that has waited since ``since``
        (time.monotonic()) may go on."""
        return (prev is None or prev in self.placed or prev in self.failed
                or time.monotonic() - since >= self.wait_s)


class Session:
    """One acquisition, registered scan by scan as the scans come in."""

    def __init__(self, params: dict | None = None, priors: list[dict] | None = None):
        self.params = params or {}
        self.settings = Settings.from_params(self.params)    # every key checked (core/settings.py)
        self.voxel_size = self.settings.voxel_size
        self.map_voxel = self.settings.map.map_voxel_size
        # /tls/map kept incrementally: a scan is (re)placed when it is new or moved by more than this
        # fraction of the map voxel (core/merged_map.py)
        self.map = MergedMap(self.map_voxel, self.settings.map.map_move_fraction)
        self.ingest = ScanIngest(self.params)
        self.site = site_reference_of(self.params)
        try:
            self.prealigner = prealignment.Prealigner(
                prealignment.PrealignmentConfig.from_dict(self.params.get("prealignment")), self.site)
        except ValueError as e:
            raise ConfigError(str(e)) from None
        self.registration = RegistrationStage(self.params, self.voxel_size)
        self.network = Network(self.params)
        # the ICP start against a reference a: the prior relative to its predecessor p plus the network's
        # relative uncertainty of (a, p), from the last adjustment's factor for the chosen neighbours only
        self.registration.rel_cov_source = lambda p, scans: relative_covariances(self.network.ba, p, scans)
        self.manual = priors or []
        self.next_index = 0
        self.centroids: dict[int, np.ndarray] = {}
        self.timings: list[ScanTiming] = []
        self.state: NetworkState | None = None
        self.priors: dict[int, object] = {}
        self.sensors = SensorFeed(self.prealigner)
        self.control = ControlPointCheck.from_params(self.params)   # None without control_points.file
        self.control_report: dict | None = None
        self.pose_updates = PoseUpdates.from_params(self.params)
        from ..io.outputs import NetworkOutputs, OutputPolicy
        try:
            self.outputs = NetworkOutputs(OutputPolicy(self.params), self.network.limit_mm)
        except (TypeError, ValueError) as e:
            raise ConfigError(f"outputs: {e}") from None

    # ------------------------------------------------------------ sensors
    def on_sensor(self, kind: str, msg) -> None:
        self.sensors.feed(kind, msg)

    # ------------------------------------------------------------ scans
    def new_index(self) -> int:
        i = self.next_index
        self.next_index += 1
        return i

    def fail(self, index: int, stamp_ns: int, reason: str, stage: str) -> list[Output]:
        self.network.fail_scan(index, stamp_ns, reason)
        return self.network_outputs(stamp_ns)

    def on_scan(self, scan: Scan) -> list[Output]:
        """Register one scan; returns the messages the graph would publish for it. Call it when the
        scan message arrives (the scan is finished); the end of its still window comes from the IMU."""
        n_in = len(scan)
        t0, c0 = time.perf_counter(), time.process_time()
        return self._timed(self._register(self.ingest.process(scan), n_in), t0, c0)

    def on_cloud(self, index: int, msg) -> list[Output]:
        """:meth:`on_scan` for a PointCloud2 as it came in (checked and decoded by the ingest stage)."""
        t0, c0 = time.perf_counter(), time.process_time()
        res, n_in = self.ingest.process_cloud(index, msg)
        return self._timed(self._register(res, n_in), t0, c0)

    def _timed(self, outs: list[Output], t0: float, c0: float) -> list[Output]:
        if self.timings:
            self.timings[-1].scan_s = time.perf_counter() - t0
            self.timings[-1].scan_cpu_s = time.process_time() - c0
        return outs

    def _register(self, res, n_in: int) -> list[Output]:
        from ..io import messages as M
        from ..io import reduced, target_cloud
        scan = res.scan
        outs: list[Output] = []
        timing = ScanTiming(scan.index)
        self.timings.append(timing)
        timing.ingest_s = res.seconds
        if not res.ok:
            return self.fail(scan.index, scan.stamp_ns, res.scan.reason, "scan_ingest")
        sid = scan.id
        outs.append(Output("/tls/scans", M.POINTCLOUD2, reduced.to_msg(scan.stamp_ns, sid, res.reduced)))
        outs.append(Output("/tls/targets", M.POINTCLOUD2, target_cloud.to_msg(scan.stamp_ns, sid, res.targets)))
        self.add_targets(scan.index, res.targets)
        outs.append(Output("/tls/network/status", M.DIAGNOSTIC_ARRAY, M.diagnostic_array(scan.stamp_ns, [
            status_record(sid, "pending", "ingested: " + ScanIngest.summary(res, n_in), "scan_ingest", scan.stamp_ns,
                          res.scan.filter_report)])))
        # prealignment
        t0 = time.perf_counter()
        self._apply_manual(scan.index, scan.stamp_ns)
        prior = self.sensors.prior(scan.index, scan.stamp_ns)
        self.priors[scan.index] = prior
        timing.prealign_s = time.perf_counter() - t0
        outs.append(Output("/tls/prealignment/relative", M.ODOMETRY, relative_prior_msg(scan.stamp_ns, scan.index, prior)))
        outs.append(Output("/tls/prealignment", M.ODOMETRY,
                           M.odometry(scan.stamp_ns, "project", sid, prior.T_project_scan, prior.covariance)))
        # registration
        self.registration.add_scan(scan.index, res.reduced)
        self.centroids[scan.index] = res.reduced.centroids
        self.network.add_scan(scan.index, scan.stamp_ns, prior.T_project_scan, prior.covariance)
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            outcome = self.registration.register(scan.index, prior.T_project_scan, prior.covariance,
                                                 relative_of(prior))
        except Exception as e:  # never take the run down: the scan ends failed with the error (as the ICP node)
            return outs + self.fail(scan.index, scan.stamp_ns, f"registration error: {type(e).__name__}: {e}",
                                    "icp_registration")
        timing.icp_s, timing.icp_cpu_s = time.perf_counter() - t0, time.process_time() - c0
        outs += self.add_outcome(outcome, scan.stamp_ns, prior)
        # block adjustment
        t0, c0 = time.perf_counter(), time.process_time()
        self.state = self.network.adjust()
        timing.adjust_s, timing.adjust_cpu_s = time.perf_counter() - t0, time.process_time() - c0
        for s in self.state.scans:
            # only the poses this adjustment moved go back to the stages (O(changed), not O(scans))
            if s.T is not None and s.status in ("registered", "flagged"):
                if self.pose_updates.changed(s.index, s.T):
                    if s.index in self.registration.voxels:
                        self.registration.anchor(s.index, s.T, s.covariance)
                    self.prealigner.set_registered_pose(s.index, s.T, s.covariance if s.covariance is not None
                                                        else np.zeros((6, 6)))
            elif s.status == "failed" and self.pose_updates.detached(s.index):
                # detached by the adjustment (its registrations removed as blunders): later priors no longer
                # start from its pose, and a scan registered only to it is not placed in the network by it
                self.prealigner.clear_registered_pose(s.index)
                if s.index in self.registration.refs:
                    self.registration.islands.add(s.index)
        self.check_control_points()
        outs += self.network_outputs(scan.stamp_ns)
        return outs

    def add_outcome(self, outcome, stamp_ns: int, prior) -> list[Output]:
        """Enter a registration outcome into the network (the same path the block_adjuster node takes
        from /tls/registrations and the ICP status records)."""
        from ..io import messages as M
        outs = []
        sid = scan_id(outcome.index)
        gnss = (getattr(prior, "gnss_enu", None), getattr(prior, "gnss_cov", None))
        if outcome.datum:
            self.network.add_inclination(outcome.index, prior.T_project_scan, prior.covariance,
                                         measured=getattr(prior, "roll_pitch_measured", None))
            self.network.set_datum(outcome.index, outcome.T_project_scan, frame=getattr(prior, "frame", "first_scan"),
                                   heading_var=float(np.asarray(prior.covariance)[5, 5]))
            self.network.add_gnss(outcome.index, *gnss)
            return outs
        records = []
        for p in outcome.pairs:
            rec = pair_record(p, stamp_ns)
            records.append(rec)
            if p.result.accepted:
                self.network.add_registration(p.a, p.b, p.result.T, p.result.covariance, rec,
                                              T_b_initial=outcome.T_project_scan)
                outs.append(Output("/tls/registrations", M.ODOMETRY,
                                   M.odometry(stamp_ns, scan_id(p.a), sid, p.result.T, p.result.covariance)))
            else:
                self.network.add_registration(p.a, p.b, p.result.T, p.result.covariance, rec)
        self.network.add_inclination(outcome.index, prior.T_project_scan, prior.covariance,
                                     measured=getattr(prior, "roll_pitch_measured", None))
        self.network.add_gnss(outcome.index, *gnss)
        if not outcome.accepted:
            self.network.unregistered(outcome.index, stamp_ns, outcome.reason)
            records.append(status_record(sid, "failed", outcome.reason, "icp_registration", stamp_ns,
                                         {"role": "unregistered"}))
        outs.append(Output("/tls/network/status", M.DIAGNOSTIC_ARRAY, M.diagnostic_array(stamp_ns, records)))
        return outs

    def _apply_manual(self, index: int, stamp_ns: int):
        for m in self.manual:
            if m["index"] == index or (m["stamp_ns"] is not None and int(m["stamp_ns"]) == stamp_ns):
                self.prealigner.set_manual_prior(index, m["T"], m["sigma_xyz_m"], m["sigma_rpy_deg"])

    def add_targets(self, index: int, targets) -> None:
        """The targets extracted from scan ``index`` (scan frame), for the control-point check."""
        if self.control is not None:
            self.control.set_targets(index, targets)

    def check_control_points(self) -> dict | None:
        """Check points after the latest adjustment (None without control points): the residual table of
        the guide's Figure 31 for the registered scans (core/control_points.py)."""
        if self.control is None or self.state is None:
            return None
        poses = {s.index: s.T for s in self.state.scans if s.T is not None and s.status in ("registered", "flagged")}
        self.control_report = self.control.evaluate(poses)
        return self.control_report

    def on_manual(self, msg) -> None:
        self.sensors.manual(msg)

    def network_outputs(self, stamp_ns: int, full: bool | None = None) -> list[Output]:
        """The network outputs of this update (io/outputs.py NetworkOutputs): what changed since the last
        update, and every ``outputs.snapshot_every``-th update (``full`` None) or when ``full`` is True the
        full snapshot with /tls/map and /tls/poses. The merged map is brought up to date only then (one
        merge for the scans since: core/merged_map.py)."""
        from ..io import messages as M
        from ..io import outputs as O
        if self.state is None:
            self.state = self.network.adjust()
        st = self.state
        outs = [Output(*o) for o in self.outputs.build(st, stamp_ns, full)]
        if self.outputs.last["full"]:
            self.map.update(st, self.centroids)
            k = next(i for i, o in enumerate(outs) if o.topic == "/tls/poses") + 1
            outs.insert(k, Output("/tls/map", M.POINTCLOUD2, O.map_cloud(self.map.centroids, self.map.counts, stamp_ns)))
        return outs

    def final_outputs(self, stamp_ns: int | None = None) -> list[Output]:
        """The full snapshot after the last update, if that one was not full (the end of a bag): what is
        recorded last is the whole network, the map included. ``stamp_ns`` None: the last update's."""
        if self.state is None or not self.outputs.pending:
            return []
        return self.network_outputs(self.outputs.last_stamp_ns if stamp_ns is None else stamp_ns, full=True)

    # ------------------------------------------------------------ results
    def poses_json(self) -> dict:
        st = self.state or self.network.adjust()
        frame = {"frame": "project", "project_frame": self.network.frame}
        if self.network.frame == "enu" and self.site is not None:
            frame["site_reference"] = {"lat_deg": self.site.lat_deg, "lon_deg": self.site.lon_deg,
                                       "h_m": self.site.h_m, "method": "project = local east-north-up frame "
                                       "at this WGS84 point (ellipsoidal height)"}
        return frame | {"final": True, "scans": [
            {"id": s.id, "index": s.index, "stamp_ns": int(s.stamp_ns), "status": s.status, "reason": s.reason,
             "T_project_scan": None if s.T is None or s.status == "failed" else s.T,
             "covariance": None if s.covariance is None or s.status == "failed" else s.covariance,
             "stationing_accuracy": None if s.sigma_position_mm is None else
             {"position_mm": s.sigma_position_mm, "orientation_mgon": s.sigma_orientation_mgon,
              "method": "sqrt of the 6x6 covariance block of the block adjustment (s0_prior^2 Q_xx), "
                        "position 3D = 1000 sqrt(trace C_tt)"}}
            for s in st.scans]}

    def registrations_json(self) -> dict:
        st = self.state or self.network.adjust()
        out = {"registrations": [
            {"name": r.name, "a": f"scan_{r.a:04d}", "b": f"scan_{r.b:04d}", "status": r.status, "reason": r.reason,
             "T_a_b": r.T, "covariance": r.covariance, "icp": r.icp,
             "partial_redundancy": {"mean": r.redundancy_mean, "components": r.redundancy,
                                    "method": "r_i = (Q_vv P)_ii per component (x y z rx ry rz); mean over 6"},
             "residuals": {"value": r.residuals, "method": "v = delta(T_a^-1 T_b, T_a_b), predicted - observed; m, rad"},
             "w_max": r.w_max}
            for r in st.registrations], "network": st.adjustment, "global_test": st.global_test}
        if self.control is not None:
            out["control_points"] = self.control_report or self.check_control_points()
        return out


def _points(session: Session, assembler: ChunkAssembler, msg, log_time_ns: int) -> list[Output]:
    """One /scanner/points message: a whole scan, or a chunk (frame '<frame>#chunk=i/n') that completes
    one. A scan gets its id when it is complete (or has failed), as in the scan_ingest node."""
    try:
        chunk = parse_chunk_frame(msg.header.frame_id)
    except ChunkError as e:
        return session.fail(session.new_index(), 0, f"malformed chunk frame id: {e}", "scan_ingest")
    if chunk is not None:
        r = assembler.add(msg, log_time_ns)
        outs = [o for f in assembler.take_evicted()
                for o in session.fail(session.new_index(), f.stamp_ns, f.reason, "scan_ingest")]
        if r is None:
            return outs
        if isinstance(r, ChunkFailure):
            return outs + session.fail(session.new_index(), r.stamp_ns, r.reason, "scan_ingest")
        t0, c0 = time.perf_counter(), time.process_time()
        return outs + session._timed(session._register(*session.ingest.process_cloud(
            session.new_index(), r.msg, stamp_ns=r.stamp_ns, frame_id=r.frame)), t0, c0)
    return session.on_cloud(session.new_index(), msg)


def process_bag(bag, out_dir, params_file=None, priors_file=None, progress: bool = True,
                control_points_file=None) -> dict:
    """The offline command: the same core in one process, deterministic (same input, same output).
    ``control_points_file`` (CSV name,x,y,z[,sigma]) overrides the parameter ``control_points.file``."""
    from ..io.bags import BagReader, BagWriter
    from ..io.results import write_json
    from ..io.report import write_report
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    params = load_params(params_file)
    if control_points_file:
        params["control_points"] = {**(params.get("control_points") or {}), "file": str(control_points_file)}
    session = Session(params, load_priors(priors_file))
    reader = BagReader(bag, INPUT_TOPICS)
    assembler = ChunkAssembler(max_points=session.ingest.max_points)
    n_scans = None
    bar = None
    if progress:
        from tqdm import tqdm
        from ..io.messages import cdr_frame_id
        frames = [cdr_frame_id(m.data) for m in BagReader(bag, ["/scanner/points"])]
        n_scans = sum(1 for f in frames if "#chunk=" not in f or "#chunk=0/" in f)
        bar = tqdm(total=n_scans, unit="scan", desc="registering")
    t_start = time.perf_counter()
    with BagWriter(out / "session.mcap") as w:
        m = None
        for m in reader:
            kind = INPUT_TOPICS.get(m.topic)
            # a chunked scan whose chunks stopped coming fails (and gets its id) before anything newer
            for f in assembler.expire(m.log_time_ns):
                for o in session.fail(session.new_index(), f.stamp_ns, f.reason, "scan_ingest"):
                    w.write_msg(o.topic, o.msgtype, o.msg, m.log_time_ns)
            if kind == "points":
                outs = []
                try:
                    msg = m.decode()
                except Exception as e:
                    outs = session.fail(session.new_index(), 0,
                                        f"malformed PointCloud2: cannot decode: {type(e).__name__}: {e}", "scan_ingest")
                else:
                    outs = _points(session, assembler, msg, m.log_time_ns)
                for o in outs:
                    w.write_msg(o.topic, o.msgtype, o.msg, m.log_time_ns)
                if bar is not None:
                    bar.n = session.next_index
                    bar.refresh()
            elif kind == "manual":
                try:
                    session.on_manual(m.decode())
                except ValueError:  # not a scan id: ignored, as the node does (it logs a warning)
                    pass
            elif kind is not None:
                try:
                    session.on_sensor(kind, m.decode())
                except Exception:  # a corrupt sensor message is skipped (the filter notes gaps)
                    pass
        last_ns = None
        for f in assembler.flush("the bag ended before the last chunk"):
            for o in session.fail(session.new_index(), f.stamp_ns, f.reason, "scan_ingest"):
                w.write_msg(o.topic, o.msgtype, o.msg, f.stamp_ns)
            last_ns = f.stamp_ns
        # the updates between the full snapshots carry only what changed: the session ends with one
        if last_ns is None:
            last_ns = m.log_time_ns if m is not None else 0   # the last message of the bag
        for o in session.final_outputs():
            w.write_msg(o.topic, o.msgtype, o.msg, last_ns)
    if bar is not None:
        bar.close()
    poses = session.poses_json()
    write_json(out / "poses.json", poses)
    write_json(out / "registrations.json", session.registrations_json())
    write_report(out / "report.html", session)
    tim = [t.total_s for t in session.timings]
    summary = {"bag": str(bag), "out": str(out), "scans": len(poses["scans"]),
               "registered": sum(1 for s in poses["scans"] if s["status"] in ("registered", "flagged")),
               "failed": sum(1 for s in poses["scans"] if s["status"] == "failed"),
               "seconds": time.perf_counter() - t_start,
               "latency_median_s": float(np.median(tim)) if tim else None,
               "latency_max_s": float(np.max(tim)) if tim else None,
               "bag_error": reader.error}
    cp = session.control_report
    if cp is not None:
        tab = cp["table"]["rows"]
        summary["control_points"] = {"n": cp["table"]["n"], "role": cp["role"],
                                     "mean_dist_m": tab.get("mean", {}).get("dist"),
                                     "max_dist_m": tab.get("maximum", {}).get("dist"),
                                     "redundancy": (cp.get("fit") or {}).get("redundancy"),
                                     "reason": cp.get("reason", "")}
    write_json(out / "timing.json", {"scans": [t.__dict__ | {"total_s": t.total_s} for t in session.timings],
                                     "summary": summary})
    return summary
