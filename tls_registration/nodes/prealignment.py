"""prealignment node: the Kalman-filter prior of every scan on /tls/prealignment (nav_msgs/Odometry,
frame ``project``, child = scan id, 6x6 covariance), and just before it the same prior relative to the
scan it was carried from on /tls/prealignment/relative (frame = that predecessor's scan id, child = scan
id, the relative pose and its 6x6 covariance in the predecessor's axes; frame ``project`` and the
absolute prior for the first scan): the ICP stage's start (core.registration.RegistrationStage.start).

Subscribes the sensor topics, /tls/scans (which scans exist and their stamps), /tls/scan_poses
(registered poses: each prior is relative to where the previous scan really is), /tls/network/status
(a scan the block adjuster detached is forgotten: later priors do not start from it; a scan whose
registration failed is no longer waited for) and /tls/manual_prealignment (overrides, frame id = scan
id). A prior waits for the registered pose of the previous scan - or for its failure on
/tls/network/status - at most ``wait_for_previous_s`` (30 s; then it is published from dead reckoning:
under load, e.g. a global search on a busy machine, a registration can take longer than 10 s, and a
prior carried past a pose about to arrive is what the offline pipeline never does). A prior also waits
until the sensor data determine it (app/sensor_feed.py ``SensorFeed.ready``: the IMU shows the motion
after the scan, or reached the next scan's start; the other sensors reached the end of the still window),
so that it is the prior the offline command computes from the same data, whatever the timing of the
messages; it waits at most ``still_wait_s`` after the scan came in (30 s; a crew that does not lift the
scanner) or until no IMU sample came for ``sensor_silence_s`` (2 s: the end of the data, the last scan
of a replay); then the newest samples end the window.
Parameters: ``prealignment.*`` (see config/prealignment_defaults.yaml), ``site.*`` (the SiteReference:
lat_deg, lon_deg, h_m, ...; needed by ``prealignment.project_frame: enu``), ``wait_for_previous_s``,
``still_wait_s``, ``sensor_silence_s``.

Each prior's status record on /tls/network/status carries, besides notes and sigmas, the values of
``app.priors.prior_values``: ``project_frame`` and the setup's averaged GNSS fix (``gnss_enu_m``,
``gnss_cov_m2``) that the block_adjuster enters in the ENU project frame. The three messages of a prior are built by
app/records.py ``prior_outputs``, which the offline session records too.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from ..app.records import prior_error_record, prior_note, prior_outputs, read_scan_pose, status_output
from ..app.sensor_feed import SensorFeed
from ..app.sensor_history import feed_history, history_gap, read_history
from ..core import prealignment
from ..core.config import site_reference_of
from ..core.feedback import PoseUpdates, PreviousScanWait, detached_scans
from ..core.scan import scan_id, scan_index
from ..io import messages as M
from ..io.qos import EVENTS_KEPT, SCANS_KEPT, STATUS_KEPT
from .common import SCAN_POSES_KEPT, TlsNode, node_config, params_dict, qos_latched, qos_sensor, run
from .rejoin import GraphRecord, RejoinWindow

#: the prior of a scan a restarted prealignment cannot carry (m, deg roll/pitch, deg heading)
RESTART_SIGMA = (10.0, 10.0, 180.0)


class PrealignmentNode(TlsNode):
    interrupt_on_stop = True  # a stop signal may cut a scan's work short (nodes/common.py run)

    def __init__(self):
        super().__init__("prealignment")
        p = params_dict(self)
        self.filter = prealignment.Prealigner(
            prealignment.PrealignmentConfig.from_dict(p.get("prealignment")), site_reference_of(p)
        )
        self.wait = PreviousScanWait(node_config(p).wait_for_previous_s)
        self.still_wait_s, self.silence_s = node_config(p).still_wait_s, node_config(p).sensor_silence_s
        self.last_imu = time.monotonic()  # when the latest IMU sample came in
        # since when this node has been running without a stall (a starved node's timer can fire before the
        # samples queued meanwhile are taken: its silence is not the sensors')
        self.awake_since = self.last_flush = time.monotonic()
        # a node restarted into a running graph takes the sensor samples it missed from the graph's recording
        # (app/sensor_history.py); until its rejoin window closes it holds those it receives
        self.history = node_config(p).sensor_history
        self.held: list[tuple[str, object]] | None = [] if self.history else None
        self.sensor_topics: dict[str, str] = {}  # recorded topic name -> kind
        self.history_newest: dict[str, int] = {}  # kind -> the newest sample stamp the history fed
        self.history_wait_s = node_config(p).history_wait_s
        self.history_since: tuple[float, int] | None = None  # (monotonic, wall ns) the rejoin window closed
        self.history_next = 0.0  # monotonic: when the recording is read again
        self.pending: dict[int, tuple[int, float]] = {}  # index -> (stamp_ns, arrival monotonic)
        self.seen: list[int] = []
        self.done: set[int] = set()
        self.published: dict[int, prealignment.Prior] = {}  # the latest prior sent of each scan
        self.pose_updates = PoseUpdates.from_params(p)  # the tolerance the adjuster publishes with
        self.sensors = SensorFeed(self.filter)
        self.rejoin = RejoinWindow(node_config(p).rejoin_wait_s, ready=lambda: False)  # ready: below
        self.graph = GraphRecord()
        self.rejoin_pending = False  # the window closed, the sensor history not yet taken
        self.rejoined = False  # True once it found the graph already running (its filter then starts blind)
        self.pub = self.raw_publisher("prealignment", qos=qos_latched(EVENTS_KEPT))
        self.pub_rel = self.raw_publisher("prealignment_relative", qos=qos_latched(EVENTS_KEPT))
        self.pub_status = self.raw_publisher("status", qos=qos_latched(STATUS_KEPT))
        for kind in ("imu", "mag", "gnss", "pressure"):
            sub = self.raw_subscription(kind, lambda m, k=kind: self.on_sample(k, m), qos=qos_sensor())
            self.sensor_topics[sub.topic_name] = kind
        self.raw_subscription("scans", self.on_scan, qos=qos_latched(SCANS_KEPT))
        poses = self.raw_subscription("scan_poses", self.on_pose, qos=qos_latched(SCAN_POSES_KEPT))
        self.rejoin.ready = lambda: poses.get_publisher_count() > 0  # the block adjuster is discovered
        self.raw_subscription("status", self.on_network_status, qos=qos_latched(STATUS_KEPT))
        self.raw_subscription("manual", self.on_manual)
        self.create_timer(0.2, self.flush)
        self.get_logger().info(f"prealignment ready: project frame {self.filter.cfg.project_frame}")

    def on_sample(self, kind: str, m):
        if kind == "imu":
            self.last_imu = time.monotonic()
        if self.held is not None:
            self.held.append((kind, m))
        elif not self.history_newest or M.stamp_ns(m.header) > self.history_newest.get(kind, -1):
            self.sensors.feed(kind, m)  # (one the history fed already is not fed again)

    def _take_history(self) -> bool:
        """The sensor samples of the graph's recording, then those held (app/sensor_history.py); False while
        the recording does not reach the samples held yet (the recorder is behind: read again in 0.5 s, for
        at most ``history_wait_s``; then the samples between are missing, and the log says so)."""
        now = time.monotonic()
        if self.history_since is None:
            self.history_since = (now, time.time_ns())
        if now < self.history_next:
            return False
        h = read_history(self.history, self.sensor_topics)
        gap = history_gap(h, self.held or [], self.history_since[1])
        if gap and now - self.history_since[0] < self.history_wait_s:
            self.history_next = now + 0.5
            return False
        held, self.held = self.held or [], None
        n_rec, n_held, self.history_newest = feed_history(self.sensors, h, held)
        # a recording in progress has no summary yet: it is read up to where it is written (io/bags.py), so
        # its "truncated" is the normal case; what was read is what counts
        end = f" (read up to: {h.error})" if h.error else ""
        self.get_logger().info(f"sensor history: {n_rec} samples from {self.history}{end}, then {n_held} received")
        if gap:
            self.get_logger().warning(f"sensor history incomplete after {self.history_wait_s:.0f} s: {gap}")
        return True

    def on_scan(self, m):
        self.rejoin.note()
        index = scan_index(m.header.frame_id)
        self.pending[index] = (M.stamp_ns(m.header), time.monotonic())
        self.sensors.note_scan(self.pending[index][0])
        self.seen.append(index)
        self.flush()

    def on_pose(self, m):
        self.rejoin.note()
        index, T, C = read_scan_pose(m)
        self.graph.pose(index, T, C)
        if self.pose_updates.changed(index, T):  # a full snapshot re-sends every pose
            self.filter.set_registered_pose(index, T, C)
        self.wait.placed_now(index)
        self.flush()

    def on_network_status(self, m):
        """A scan the block adjuster detached: later priors no longer start from its pose (as offline).
        A scan that failed in any stage will not get a registered pose: the next prior stops waiting."""
        self.rejoin.note()
        records = M.read_diagnostics(m)
        self.graph.status(records)
        for index in detached_scans(records):
            if self.pose_updates.detached(index):
                self.filter.clear_registered_pose(index)
        if self.wait.note_failures(records):
            self.flush()

    def on_manual(self, m):
        """A manual prealignment: the prior of a scan still to come, or - for a scan whose prior went out
        already (the crew dragged it on the field display) - a new prior for it (as app/session.py
        Session.retry): the ICP node registers the scan again from it."""
        try:
            index, T, C = self.sensors.manual(m)
        except ValueError as e:
            self.get_logger().warning(str(e))
            return
        earlier = self.published.get(index)
        if earlier is None:
            return
        _send_prior(self, index, earlier.stamp_ns, self.sensors.retry_prior(earlier, T, C))
        self.get_logger().info(f"{scan_id(index)}: manual prealignment from the crew: new prior published")

    def _rejoin(self):
        """The scans whose prior the running graph already has (the ICP or the block adjuster reported
        them, or they have an adjusted pose): not published again (a prior from a filter that missed
        their sensor data would differ from the one the others hold), but entered in the filter, in order,
        with their registered poses."""
        had = (self.graph.known("icp_registration", "block_adjuster") | set(self.graph.adjusted)) & set(self.pending)
        for index in sorted(had):
            # the filter's record of the scan (its registered pose is in from /tls/scan_poses): the first one
            # fixes the project frame again, the latest is where the next prior is carried from
            try:
                self.sensors.prior(index, self.pending[index][0])
            except Exception as e:
                self.get_logger().warning(f"{scan_id(index)}: not re-entered in the filter: {type(e).__name__}: {e}")
            del self.pending[index]
            self.done.add(index)
        if had:
            self.rejoined = True
            self.get_logger().info(
                f"rejoined the running graph: priors of {len(had)} scans already published, {len(self.pending)} to do"
            )

    def _after_restart(self, index: int, prior):
        """A prior the restarted filter made without a predecessor (it lost the earlier scans' sensor data)
        while the graph already has a project frame: its pose is in a frame of its own, so it is not sent
        as it is. Sent instead: the latest registered pose before the scan with the covariance of
        :data:`RESTART_SIGMA` (an honest 'somewhere near the last setup'), roll and pitch not measured."""
        prev = max(i for i in self.graph.adjusted if i < index)
        T = self.graph.adjusted[prev][0]
        sd = np.array([RESTART_SIGMA[0]] * 3 + [np.radians(RESTART_SIGMA[1])] * 2 + [np.radians(RESTART_SIGMA[2])])
        note = (
            f"prealignment restarted: no carry from the previous scan (its sensor data were lost); prior = the "
            f"registered pose of {scan_id(prev)}, sigma {RESTART_SIGMA[0]:.0f} m, roll/pitch "
            f"{RESTART_SIGMA[1]:.0f} deg, heading {RESTART_SIGMA[2]:.0f} deg"
        )
        self.get_logger().warning(f"{scan_id(index)}: {note}")
        return replace(
            prior,
            T_project_scan=np.array(T, float),
            covariance=np.diag(sd**2),
            notes=[note],
            determined=np.zeros(6, bool),
            roll_pitch_measured=False,
            relative_to=None,
            T_relative=None,
            relative_cov=None,
        )

    def _data_ready(self, index: int, stamp: int, arrived: float) -> bool:
        """Whether the prior of ``index`` may be taken now: the data determine it (a later scan that came in
        counts once the IMU has reached its start: the IMU can lag behind the scans by a queue's worth),
        or the wait is over (``still_wait_s`` since the scan came in, or no IMU sample for
        ``sensor_silence_s`` while the node ran: the IMU stopped, the newest samples end its window; offline,
        app/offline.py ``WaitingScans``, a later scan ends it then, at the same newest sample)."""
        now = time.monotonic()
        return (
            self.sensors.ready(stamp)
            or now - arrived >= self.still_wait_s
            or now - max(self.last_imu, arrived, self.awake_since) >= self.silence_s
        )

    def flush(self):
        now = time.monotonic()
        if now - self.last_flush > 1.0:  # the 0.2 s timer was held up: the node was starved
            self.awake_since = now
        self.last_flush = now
        if not self.rejoin.closed:
            if not self.rejoin.closing():
                return  # the graph's latched history is still coming in
            self.rejoin_pending = True
        if self.rejoin_pending:
            if self.held is not None and not self._take_history():
                return  # the recording does not reach what this node received yet
            self.rejoin_pending = False
            self._rejoin()
        for index in sorted(self.pending):
            stamp, arrived = self.pending[index]
            earlier = [i for i in self.seen if i < index]
            prev = max(earlier) if earlier else None
            if not self.wait.ready(prev, arrived):
                break  # keep arrival order
            if not self._data_ready(index, stamp, arrived):
                break  # the IMU has not shown the end of the scan's still window yet (the timer re-checks)
            del self.pending[index]
            try:
                prior = self.sensors.prior(index, stamp)
            except Exception as e:
                self.get_logger().error(f"{scan_id(index)}: prior failed: {type(e).__name__}: {e}")
                self.pub_status(status_output(stamp, [prior_error_record(index, stamp, e)]).msg)
                continue
            if self.rejoined and prior.relative_to is None and any(i < index for i in self.graph.adjusted):
                prior = self._after_restart(index, prior)
            _send_prior(self, index, stamp, prior)
            self.get_logger().info(f"{scan_id(index)}: prior published ({prior_note(prior)})")


def _send_prior(node, index: int, stamp: int, prior) -> None:
    """A scan's prior out (app/records.py ``prior_outputs``: relative, absolute, status record) and kept as
    the latest sent of it: a new scan's and the crew's manual prealignment of a scan alike."""
    node.published[index] = prior
    relative, absolute, status = prior_outputs(stamp, index, prior)
    node.pub_rel(relative.msg)
    node.pub(absolute.msg)
    node.pub_status(status.msg)


def main(args=None):
    return run(PrealignmentNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
