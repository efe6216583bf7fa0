"""One acquisition registered scan by scan: scan ingest -> prealignment -> ICP -> block adjustment.

:class:`Session` holds one acquisition. The offline command (app/offline.py ``process_bag``) feeds it a
bag's messages in log-time order in one process, deterministically; the nodes each run one of its stages
(``ScanIngest``, ``Prealigner``, ``RegistrationStage``, ``Network``) behind their topics, and the
block_adjuster node enters what it receives through :meth:`Session.add_datum` and builds its outputs
with :meth:`Session.network_outputs`. Every stage's messages and records come from app/records.py,
the same builders the nodes publish with.

After each adjustment the poses it moved go back to the prealignment filter and the registration
stage, and a scan it detached is forgotten there (core/feedback.py, "the one feedback loop").

Control points (``control_points.file``): the targets the ingest stage extracts (core/targets.py; on the
graph they travel on /tls/targets) are checked against check points after every adjustment
(core/control_points.py), and control points of role ``control`` (in the site's CRS) enter the block
adjustment as its datum before it (core/control_datum.py): :meth:`Session.adjust`, which the
block_adjuster node calls too.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from ..core import prealignment
from ..core.adjustment import relative_covariances
from ..core.config import ConfigError, load_keys, site_reference_of
from ..core.control_datum import ControlDatum
from ..core.feedback import PoseUpdates, relative_of
from ..core.georeference import GeoreferenceError, ProjectToCrs, crs_of, crs_poses
from ..core.merged_map import MapConfig, MergedMap
from ..core.network import Network, NetworkState
from ..core.registration import RegistrationStage
from ..core.scan import PLACED, Scan, scan_id
from ..core.settings import Settings
from ..io import messages as M
from ..io.control_points import control_points_of
from ..io.outputs import NetworkOutputs, map_cloud
from ..io.scan_store import ScanStore
from . import records
from .ingest import CloudIngest
from .records import Output
from .sensor_feed import SensorFeed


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


class Session:
    """One acquisition, registered scan by scan as the scans come in."""

    def __init__(self, params: dict | None = None, priors: list[dict] | None = None, scan_store=None):
        """``scan_store``: a folder for the per-scan file cache (io/scan_store.py) of the reduced scans
        and the ICP models, only the working set in memory; None: all in memory."""
        self.params = params or {}
        self.settings = Settings.from_params(self.params)  # every key checked (core/settings.py)
        self.voxel_size = self.settings.voxel_size
        self.map_voxel = self.settings.map.map_voxel_size
        # /tls/map kept incrementally: a scan is (re)placed when it is new or moved by more than this
        # fraction of the map voxel (core/merged_map.py)
        # with the file cache, the map does not keep each scan's contribution (a second copy of its points)
        self.map = MergedMap(self.map_voxel, self.settings.map.map_move_fraction, keep_contributions=scan_store is None)
        self.ingest = CloudIngest(self.params)
        self.site = site_reference_of(self.params)
        self.georeference = None  # project (ENU) -> the site's CRS, when site.crs is set
        if self.site is not None and self.site.crs:
            try:
                self.georeference = ProjectToCrs(
                    crs_of(self.site.crs), (self.site.lat_deg, self.site.lon_deg, self.site.h_m)
                )
            except GeoreferenceError as e:
                raise ConfigError(f"site.crs: {e}") from None
        try:
            self.prealigner = prealignment.Prealigner(
                prealignment.PrealignmentConfig.from_dict(self.params.get("prealignment")), self.site
            )
        except ValueError as e:
            raise ConfigError(str(e)) from None
        self.registration = RegistrationStage(self.params, self.voxel_size)
        self.scan_stores: list[ScanStore] = []
        # each scan's reduced points (scan frame), for its overlap keys and the merged map
        self.centroids: dict[int, np.ndarray] = {}
        if scan_store is not None:
            # the working set: a new scan's candidates and island retries, with room for the searches
            net = self.registration
            keep = 2 * (net.max_attempts + net.island_retries + net.global_neighbours) + 4
            net.voxels = ScanStore(scan_store, "voxels", keep)
            net.models = ScanStore(scan_store, "model", keep)
            # one store of the points for the stage and the map: read when a scan moved, not all in memory
            self.centroids = net.centroids = ScanStore(scan_store, "centroids", keep)
            self.scan_stores = [net.voxels, net.models, self.centroids]
        self.network = Network(self.params)
        # the ICP start against a reference a: the prior relative to its predecessor p plus the network's
        # relative uncertainty of (a, p), from the last adjustment's factor for the chosen neighbours only
        # (the last local adjustment's for the scans it placed: Network.solution_of)
        self.registration.rel_cov_source = lambda p, scans: relative_covariances(self.network.solution_of(p), p, scans)
        self.manual = priors or []
        self.voxel_notes: dict[int, str] = {}  # each ingested scan's words on its voxel (core/ingest.py)
        self.next_index = 0
        self.timings: list[ScanTiming] = []
        self.state: NetworkState | None = None
        self.priors: dict[int, object] = {}
        self.attempts: dict[int, int] = {}  # scans registered again from a manual prealignment: the latest attempt
        self.sensors = SensorFeed(self.prealigner)
        # None without control_points.file; check points, or the control datum (role control)
        self.control = control_points_of(self.params, self.georeference)
        self.control_report: dict | None = None
        self.pose_updates = PoseUpdates.from_params(self.params)
        try:
            self.outputs = NetworkOutputs(self.settings.outputs, self.network.limit_mm)
        except (TypeError, ValueError) as e:
            raise ConfigError(f"outputs: {e}") from None

    def close(self) -> None:
        """Remove the per-scan file cache (the result files do not need it)."""
        for st in self.scan_stores:
            st.remove()

    # ------------------------------------------------------------ sensors
    def on_sensor(self, kind: str, msg) -> None:
        self.sensors.feed(kind, msg)

    def on_manual(self, msg) -> list[Output]:
        """/tls/manual_prealignment: the prior of a scan still to come, or - for a scan whose prior was made
        already (the crew dragged a failed or doubtful scan on the field display) - the scan registered
        again from it (:meth:`retry`); returns the messages of that. Raises ValueError for a bad message
        (sensor_feed.SensorFeed.manual) or a scan that cannot be registered again."""
        index, T, C = self.sensors.manual(msg)
        if index not in self.priors:
            return []
        return self.retry(index, T, C)

    # ------------------------------------------------------------ scans
    def new_index(self) -> int:
        i = self.next_index
        self.next_index += 1
        return i

    def fail(self, index: int, stamp_ns: int, reason: str, stage: str) -> list[Output]:
        """A scan that failed before the network (ingest, malformed): its final status. The network state
        of the last adjustment gets the scan too (no new adjustment: nothing in it changed), so that a
        failed scan after the last good one is in the outputs and poses.json."""
        self.network.fail_scan(index, stamp_ns, reason)
        if self.state is not None:
            self.state = replace(self.state, scans=sorted(self.network.scans.values(), key=lambda s: s.index))
        return self.network_outputs(stamp_ns)

    def on_scan(self, scan: Scan) -> list[Output]:
        """Register one scan; returns the messages the graph would publish for it. Call it when the
        scan message arrives (the scan is finished); the end of its still window comes from the IMU."""
        n_in = len(scan)
        t0, c0 = time.perf_counter(), time.process_time()
        return self._timed(self._register(self.ingest.process(scan), n_in), t0, c0)

    def on_cloud(self, index: int, msg, stamp_ns: int | None = None, frame_id: str | None = None) -> list[Output]:
        """:meth:`on_scan` for a PointCloud2 as it came in (checked and decoded by the ingest stage);
        ``stamp_ns`` / ``frame_id``: those of a scan reassembled from chunks, else the message's."""
        t0, c0 = time.perf_counter(), time.process_time()
        res, n_in = self.ingest.process_cloud(index, msg, stamp_ns=stamp_ns, frame_id=frame_id)
        return self._timed(self._register(res, n_in), t0, c0)

    def ingest_cloud(self, index: int, msg, stamp_ns: int | None = None, frame_id: str | None = None):
        """The ingest stage of :meth:`on_cloud` alone (core/ingest.py ``IngestResult``, points in), as the
        scan_ingest node runs it when the scan comes in; :meth:`register_ingested` does the rest once the
        scan's prior can be taken (app/offline.py ``WaitingScans``)."""
        return self.ingest.process_cloud(index, msg, stamp_ns=stamp_ns, frame_id=frame_id)

    def register_ingested(self, res, n_in: int) -> list[Output]:
        """An :meth:`ingest_cloud` result through prealignment, ICP and the block adjustment."""
        t0, c0 = time.perf_counter(), time.process_time()
        return self._timed(self._register(res, n_in), t0, c0)

    def _timed(self, outs: list[Output], t0: float, c0: float) -> list[Output]:
        """``outs``, with the whole scan's wall and CPU time since ``t0`` / ``c0`` in its timing."""
        if self.timings:
            self.timings[-1].scan_s = time.perf_counter() - t0
            self.timings[-1].scan_cpu_s = time.process_time() - c0
        return outs

    def _register(self, res, n_in: int) -> list[Output]:
        """An ingested scan (core/ingest.py ``IngestResult``) through prealignment, ICP and the block
        adjustment; the messages of every stage, in the order the graph sends them."""
        scan = res.scan
        timing = ScanTiming(scan.index)
        self.timings.append(timing)
        timing.ingest_s = res.seconds
        outs = records.ingest_outputs(res, n_in, scan.stamp_ns)
        if not res.ok:
            return outs + self.fail(scan.index, scan.stamp_ns, res.scan.reason, "scan_ingest")
        self.follow_voxel(res.reduced.voxel_size)
        self.voxel_notes[scan.index] = res.voxel_note
        self.add_targets(scan.index, res.targets)
        # prealignment
        t0 = time.perf_counter()
        self._apply_manual(scan.index, scan.stamp_ns)
        prior = self.sensors.prior(scan.index, scan.stamp_ns)
        self.priors[scan.index] = prior
        timing.prealign_s = time.perf_counter() - t0
        outs += records.prior_outputs(scan.stamp_ns, scan.index, prior)
        # registration
        self.registration.add_scan(scan.index, res.reduced, res.noise)
        self.centroids[scan.index] = res.reduced.centroids
        self.network.add_scan(
            scan.index,
            scan.stamp_ns,
            prior.T_project_scan,
            prior.covariance,
            absolute=getattr(prior, "absolute", False),
        )
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            outcome = self.registration.register(scan.index, prior.T_project_scan, prior.covariance, relative_of(prior))
        except Exception as e:  # never take the run down: the scan ends failed with the error (as the ICP node)
            err = records.registration_error_record(scan.index, scan.stamp_ns, e)
            return (
                outs
                + [records.status_output(scan.stamp_ns, [err])]
                + self.fail(scan.index, scan.stamp_ns, err["values"]["reason"], "icp_registration")
            )
        timing.icp_s, timing.icp_cpu_s = time.perf_counter() - t0, time.process_time() - c0
        outs += self.add_outcome(outcome, scan.stamp_ns, prior)
        # block adjustment
        t0, c0 = time.perf_counter(), time.process_time()
        self.adjust()
        timing.adjust_s, timing.adjust_cpu_s = time.perf_counter() - t0, time.process_time() - c0
        self._feed_back(self.state)
        outs += self.network_outputs(scan.stamp_ns)
        return outs

    def follow_voxel(self, v: float) -> None:
        """``scene_preset: auto``: the first ingested scan decided the project voxel ``v`` (core/ingest.py;
        on the graph the block_adjuster node reads it from /tls/scans); the registration stage (the ICP
        and its search lengths) and the map voxel follow it before that scan enters them."""
        if v == self.voxel_size or self.registration.voxels:
            return
        self.voxel_size = v
        self.registration.set_voxel(v)
        mc = load_keys(MapConfig, self.params)
        if mc.map_voxel_size is None and not self.centroids:  # the map voxel follows the reduction voxel
            self.map_voxel = mc.at_voxel(v).map_voxel_size
            self.map = MergedMap(self.map_voxel, mc.map_move_fraction, self.map.keep_contributions)

    def _feed_back(self, state: NetworkState) -> None:
        """The adjusted poses back to the stages (core/feedback.py): only those this adjustment moved
        (O(changed), not O(scans)); a scan it detached is forgotten."""
        for s in state.scans:
            if s.placed_by == "prior":
                # placed by its prior only (not connected to the datum): no registered pose for the filter,
                # and for the ICP an island (its pose is a prior) until a registration connects it
                if self.pose_updates.detached(s.index):
                    self.prealigner.clear_registered_pose(s.index)
                if s.index in self.registration.refs:
                    self.registration.islands.add(s.index)
            elif s.T is not None and s.status in PLACED:
                if self.pose_updates.changed(s.index, s.T):
                    if s.index in self.registration.voxels:
                        self.registration.anchor(s.index, s.T, s.covariance)
                    self.prealigner.set_registered_pose(
                        s.index, s.T, s.covariance if s.covariance is not None else np.zeros((6, 6))
                    )
            elif s.status == "failed" and self.pose_updates.detached(s.index):
                # detached by the adjustment (its registrations removed as blunders): later priors no longer
                # start from its pose, and a scan registered only to it is not placed in the network by it
                self.prealigner.clear_registered_pose(s.index)
                if s.index in self.registration.refs:
                    self.registration.islands.add(s.index)

    # ------------------------------------------------------------ the network
    def add_datum(self, index: int, T: np.ndarray, prior) -> None:
        """The first registered scan into the network: its inclination, the datum at ``T`` (in the frame
        of the prior) and its GNSS fix. ``prior``: a core.prealignment.Prior, or on the graph the one
        app/priors.py ``prior_from_values`` rebuilds from the prealignment's status record."""
        self.network.add_inclination(
            index, prior.T_project_scan, prior.covariance, measured=getattr(prior, "roll_pitch_measured", None)
        )
        self.network.set_datum(
            index, T, frame=getattr(prior, "frame", "first_scan"), heading_var=float(np.asarray(prior.covariance)[5, 5])
        )
        self.network.add_gnss(index, getattr(prior, "gnss_enu", None), getattr(prior, "gnss_cov", None))

    def add_outcome(self, outcome, stamp_ns: int, prior) -> list[Output]:
        """Enter a registration outcome into the network (the same path the block_adjuster node takes
        from /tls/registrations and the ICP status records); returns the ICP stage's messages of it
        (app/records.py ``icp_outputs``, what the ICP node publishes)."""
        icp = records.icp_outputs(outcome.index, outcome, stamp_ns)
        if outcome.datum:
            self.add_datum(outcome.index, outcome.T_project_scan, prior)
            return icp.outputs
        self._enter_pairs(outcome, icp.pair_records)
        self.network.add_inclination(
            outcome.index, prior.T_project_scan, prior.covariance, measured=getattr(prior, "roll_pitch_measured", None)
        )
        self.network.add_gnss(outcome.index, getattr(prior, "gnss_enu", None), getattr(prior, "gnss_cov", None))
        if not outcome.accepted:
            self.network.unregistered(outcome.index, stamp_ns, outcome.reason)
        return icp.outputs

    def _enter_pairs(self, outcome, pair_records: list[dict]) -> None:
        """The pairs of an outcome (and the islands re-tried against it) into the network; a scan registered
        again (``outcome.attempt`` > 1) starts the adjustment at its new pose."""
        again = outcome.attempt > 1
        for p, rec in zip(list(outcome.pairs) + list(outcome.retries), pair_records):
            if p.result.accepted:
                self.network.add_registration(
                    p.a,
                    p.b,
                    p.result.T,
                    p.result.covariance,
                    rec,
                    T_b_initial=outcome.T_project_scan if p.b == outcome.index else None,
                    replace_initial=again and p.b == outcome.index,
                )
            else:
                self.network.add_registration(p.a, p.b, p.result.T, p.result.covariance, rec)

    def retry(self, index: int, T: np.ndarray, C: np.ndarray) -> list[Output]:
        """Scan ``index`` registered again from the crew's manual prealignment (pose ``T``, covariance ``C``
        in the project frame): its new prior, its registration against every other registered scan
        (RegistrationStage.retry), the registrations into it of the earlier attempt replaced by the new
        ones (Network.supersede_registrations), the block adjustment; the messages of each stage, as the
        graph sends them (the prealignment node's new prior, the ICP node's outcome with its ``attempt``,
        the block adjuster's update). Raises ValueError for a scan without a cloud or the datum."""
        earlier = self.priors[index]
        if index == self.network.datum_scan:
            raise ValueError(f"{scan_id(index)} is the datum (the project frame): it is not registered again")
        if index not in self.registration.voxels:
            raise ValueError(f"{scan_id(index)}: no reduced scan to register (it failed before registration)")
        stamp = int(earlier.stamp_ns)
        prior = self.sensors.retry_prior(earlier, T, C)
        self.priors[index] = prior
        outs = records.prior_outputs(stamp, index, prior)
        self.attempts[index] = self.attempts.get(index, 1) + 1
        try:
            outcome = self.registration.retry(index, prior.T_project_scan, prior.covariance, self.attempts[index])
        except Exception as e:  # never take the run down (as on_scan)
            err = records.registration_error_record(index, stamp, e)
            return outs + [records.status_output(stamp, [err])]
        self.network.add_scan(index, stamp, prior.T_project_scan, prior.covariance)
        icp = records.icp_outputs(index, outcome, stamp)
        self.network.supersede_registrations(index)
        self._enter_pairs(outcome, icp.pair_records)
        if not outcome.accepted:
            self.network.unregistered(index, stamp, outcome.reason)
        outs += icp.outputs
        self.adjust()
        self._feed_back(self.state)
        return outs + self.network_outputs(stamp)

    def _apply_manual(self, index: int, stamp_ns: int):
        for m in self.manual:
            if m["index"] == index or (m["stamp_ns"] is not None and int(m["stamp_ns"]) == stamp_ns):
                self.prealigner.set_manual_prior(index, m["T"], m["sigma_xyz_m"], m["sigma_rpy_deg"])

    def add_targets(self, index: int, targets) -> None:
        """The targets extracted from scan ``index`` (scan frame), for the control-point check."""
        if self.control is not None:
            self.control.set_targets(index, targets)

    def adjust(self, full: bool = False) -> NetworkState:
        """The block adjustment after new observations (``full``: the full adjustment, no local one): the
        control points of role ``control`` matched to the targets of the scans placed so far and entered
        first (in a first-scan project frame through the levelled transform project -> site ENU they
        determine, core/control_datum.py), then the network adjusted, then the control-point residuals."""
        if isinstance(self.control, ControlDatum):
            net = self.network
            placed = {k for k, s in net.scans.items() if s.status != "failed" and s.placed_by != "prior"}
            self.control.enter(net.ba, placed, frame=net.frame)
            self.control.retest(net.ba)  # a good point removed while the network was weak (masking)
            if net.frame == "enu":
                net.control_heading_sigma = self.control.datum_state(net.ba)["heading_sigma_rad"]
        # with control points every adjustment is a full one (as the datum they enter and leave it; as
        # check points their residuals come from the whole network's covariances)
        self.state = self.network.adjust(full=full or self.control is not None)
        if isinstance(self.control, ControlDatum):
            self.control.after_solve(self.network.ba, self.network.last)
        self.check_control_points()
        return self.state

    def settle(self) -> bool:
        """The full adjustment after local ones (core/network Network.adjust): at the end of a run (the
        offline command's last outputs, the block_adjuster's trailing snapshot) every scan and registration
        gets the full adjustment's pose, covariance and status. True when it ran."""
        if self.state is None or self.network.settled:
            return False
        self.adjust(full=True)
        return True

    def check_control_points(self) -> dict | None:
        """The control-point residuals after the latest adjustment (None without control points): the
        residual table of the guide's Figure 31 for the placed scans (check points: core/control_points.py;
        the control datum: core/control_datum.py)."""
        if self.control is None or self.state is None:
            return None
        poses = {s.index: s.T for s in self.state.scans if s.T is not None and s.status in PLACED}
        if not isinstance(self.control, ControlDatum):
            self.control_report = self.control.evaluate(poses)
        else:
            self.control_report = self.control.evaluate(poses, self.network.ba)
        return self.control_report

    def network_outputs(self, stamp_ns: int, full: bool | None = None) -> list[Output]:
        """The network outputs of this update (io/outputs.py NetworkOutputs): what changed since the last
        update, and every ``outputs.snapshot_every``-th update (``full`` None) or when ``full`` is True the
        full snapshot with /tls/map and /tls/poses. The merged map is brought up to date only then (one
        merge for the scans since: core/merged_map.py)."""
        if self.state is None:
            self.state = self.network.adjust()
        st = self.state
        outs = [Output(*o) for o in self.outputs.build(st, stamp_ns, full)]
        if self.outputs.last["full"]:
            self.map.update(st, self.centroids)
            k = next(i for i, o in enumerate(outs) if o.topic == "/tls/poses") + 1
            outs.insert(k, Output("/tls/map", M.POINTCLOUD2, map_cloud(self.map.centroids, self.map.counts, stamp_ns)))
        return outs

    def final_outputs(self, stamp_ns: int | None = None) -> list[Output]:
        """The full snapshot after the last update, if that one was not full (the end of a bag): what is
        recorded last is the whole network, the map included. ``stamp_ns`` None: the last update's."""
        settled = self.settle()
        if self.state is None or not (self.outputs.pending or settled):
            return []
        return self.network_outputs(self.outputs.last_stamp_ns if stamp_ns is None else stamp_ns, full=True)

    # ------------------------------------------------------------ results
    def poses_json(self) -> dict:
        self.settle()
        st = self.state or self.network.adjust()
        frame = {"frame": "project", "project_frame": self.network.frame}
        if self.network.frame == "enu" and self.site is not None:
            frame["site_reference"] = {
                "lat_deg": self.site.lat_deg,
                "lon_deg": self.site.lon_deg,
                "h_m": self.site.h_m,
                "method": "project = local east-north-up frame at this WGS84 point (ellipsoidal height)",
            }
            if self.georeference is not None:
                frame["site_reference"]["crs"] = self.site.crs
                placed = [s for s in st.scans if s.T is not None and s.status in PLACED]
                cov = {s.id: s.covariance for s in placed if s.covariance is not None}
                frame["crs"] = crs_poses(self.georeference, [(s.id, s.T) for s in placed], cov)
                if isinstance(self.control, ControlDatum) and self.control.last is not None:
                    d = self.control.last["datum"]
                    frame["crs"]["datum"] = {
                        "control_points": d["control_points"],
                        "holds_datum": d["holds_datum"],
                        "rejected": [r["control_point"] for r in self.control.last["rejected"]],
                        "file": self.control.source,
                        "method": "control points in the CRS as weighted observations of the block adjustment "
                        "(core/control_datum.py); " + d["rule"],
                    }
        elif isinstance(self.control, ControlDatum) and self.control.T_site_project() is not None:
            # a first-scan project frame the control points tied to the site: poses in the CRS through it
            placed = [(s.id, s.index, s.T) for s in st.scans if s.T is not None and s.status in PLACED]
            frame |= self.control.crs_json(self.network.ba, placed, self.georeference, self.site)
        last = self.network.last
        offsets = {} if last is None else last.inclinometer_offsets
        return frame | {
            "voxel": self._voxel_json(),
            "final": True,
            "inclinometer_offset": {k: v | {"test": self.network.offset_test} for k, v in offsets.items()}
            or ({"test": self.network.offset_test} if self.network.offset_test else None),
            "scans": [
                {
                    "id": s.id,
                    "index": s.index,
                    "stamp_ns": int(s.stamp_ns),
                    "status": s.status,
                    "reason": s.reason,
                    "T_project_scan": None if s.T is None or s.status == "failed" else s.T,
                    "covariance": None if s.covariance is None or s.status == "failed" else s.covariance,
                    "placed_by": s.placed_by or ("adjustment" if s.T is not None and s.status != "failed" else None),
                    "noise": self._noise_of(s.index),
                    "voxel_reason": self.voxel_notes.get(s.index),
                    "stationing_accuracy": None
                    if s.sigma_position_mm is None
                    else {
                        "position_mm": s.sigma_position_mm,
                        "orientation_mgon": s.sigma_orientation_mgon,
                        "method": "sqrt of the 6x6 covariance block of the block adjustment (s0_prior^2 Q_xx), "
                        "position 3D = 1000 sqrt(trace C_tt)",
                    },
                }
                for s in st.scans
            ],
        }

    def _voxel_json(self) -> dict:
        """The project's reduction voxel and why (``scene_preset: auto``: the choice of the first scan,
        core/voxels/choice.py, with the rule's inputs)."""
        sc = self.settings.scene
        out = {"voxel_m": self.voxel_size, "scene_preset": sc.scene_preset, "voxel_size": sc.voxel_size}
        choice = self.ingest.voxel_choice
        if choice is not None:
            out |= {"from_scan": scan_id(self.ingest.voxel_scan), "choice": choice.to_dict(), "reason": choice.text()}
        else:
            out["reason"] = (
                "voxel_size as configured"
                if sc.voxel_size
                else f"scene_preset {sc.scene_preset} as configured"
                if not sc.auto
                else "chosen by the scan_ingest node from the first scan (its status record, voxel_reason)"
                if self.centroids
                else "no scan ingested yet"
            )
        return out

    def _noise_of(self, index: int) -> dict | None:
        """The scan's measured noise and point spacing (core/noise.py ScanNoise), None for a scan that
        failed before it was measured."""
        n = self.registration.noise.get(index)
        if n is None:
            return None
        return n.to_dict() | {
            "method": "shortest-half mode of sqrt(lambda_min n/(n-3)) / |cos incidence| over planar voxels; "
            "m, sigma(r) = a_m + b r"
        }

    def registrations_json(self) -> dict:
        self.settle()
        st = self.state or self.network.adjust()
        out = {
            "registrations": [
                {
                    "name": r.name,
                    "a": scan_id(r.a),
                    "b": scan_id(r.b),
                    "status": r.status,
                    "reason": r.reason,
                    "T_a_b": r.T,
                    "covariance": r.covariance,
                    "icp": r.icp,
                    "partial_redundancy": {
                        "mean": r.redundancy_mean,
                        "components": r.redundancy,
                        "method": "r_i = (Q_vv P)_ii per component (x y z rx ry rz); mean over 6",
                    },
                    "residuals": {
                        "value": r.residuals,
                        "method": "v = delta(T_a^-1 T_b, T_a_b), predicted - observed; m, rad",
                    },
                    "w_max": r.w_max,
                }
                for r in st.registrations
            ],
            "network": st.adjustment,
            "global_test": st.global_test,
        }
        if self.control is not None:
            out["control_points"] = self.control_report or self.check_control_points()
        return out
