"""icp_registration node: each new scan against the already-registered scans.

Subscribes /tls/scans (reduced scans), /tls/prealignment (priors), /tls/prealignment/relative (the
prior relative to its predecessor), /tls/network/relative_poses (the network's relative covariances to
the latest registered scan: with the relative prior the ICP start's covariance, as offline in
app.session.Session), /tls/scan_poses (adjusted poses of the registered scans) and /tls/network/status
(a scan the block adjuster detached is an island again). Scans are registered in index order as soon as
scan and prior are both in (and the relative prior, once the prealignment node has sent any, for at
most ``wait_for_relative_s``; without it the start comes from the absolute prior) and once the
previous scan this node registered is placed by the block adjuster (its pose on /tls/scan_poses, so that
the network's relative covariances to it are in) or known not placed (its registration failed here, or
any stage reported it failed), for at most ``wait_for_previous_s`` (30 s) after the prior's arrival:
offline (app.session.Session) the adjustment after scan k-1 always comes before the registration of
scan k, and on a starved machine a registration started from the stage's own unadjusted pose of k-1 and
without the network's relative covariances is not what the offline pipeline computes;
every accepted pairwise registration goes out on /tls/registrations (nav_msgs/Odometry, frame = scan A,
child = scan B, covariance), and every registration - accepted, flagged or rejected, with its reasons,
weak directions and numbers - and every scan that could not be registered gets a status on
/tls/network/status (app/records.py ``icp_outputs``, which the offline session records too). Parameters:
``icp.*``, ``network.*``, ``voxel_size`` / ``scene_preset``.

Rejoining a running graph (a restart by the launcher, nodes/rejoin.py): every input is subscribed
transient local, so the node first takes in what the graph kept (``rejoin_wait_s``); then every scan with
an adjusted pose on /tls/scan_poses is a reference again at that pose (with its stationing accuracy),
every scan the block adjuster reports placed by its prior or failed (with a cloud and a prior) an island
at its prior, all of them done; the other scans are registered as they would have been. Its own
registrations died with the old process; the block adjuster already holds them.
"""

from __future__ import annotations

import time

import numpy as np

from ..app.records import (
    icp_outputs,
    read_prior,
    read_relative_pose,
    read_relative_prior,
    read_scan_pose,
    registration_error_record,
    status_output,
)
from ..core.config import voxel_size_of
from ..core.feedback import PoseUpdates, PreviousScanWait, detached_scans
from ..core.registration import RegistrationStage
from ..core.scan import scan_id, scan_index
from ..io import messages as M
from ..io import reduced
from ..io.qos import EVENTS_KEPT, SCANS_KEPT, STATUS_KEPT
from .common import SCAN_POSES_KEPT, TlsNode, node_config, params_dict, qos_latched, run
from .rejoin import GraphRecord, RejoinWindow


class IcpRegistrationNode(TlsNode):
    interrupt_on_stop = True  # a stop signal may cut a scan's work short (nodes/common.py run)

    def __init__(self):
        super().__init__("icp_registration")
        p = params_dict(self)
        self.voxel_size = voxel_size_of(p)
        self.stage = RegistrationStage(p, self.voxel_size)
        self.clouds: dict[int, object] = {}
        self.priors: dict[int, tuple[int, np.ndarray, np.ndarray]] = {}
        self.relatives: dict[int, tuple | None] = {}  # index -> (p, T_p_b, cov_p_b) or None (first scan)
        self.wait_rel_s = node_config(p).wait_for_relative_s
        # the previous scan's adjustment (placed: seen on /tls/scan_poses; failed: here or elsewhere)
        self.wait = PreviousScanWait(node_config(p).wait_for_previous_s)
        self.prior_arrival: dict[int, float] = {}
        self.done: set[int] = set()
        self.attempts: dict[int, int] = {}  # scans with more than one prior: the latest attempt
        self.retries: list[int] = []  # scans to register again (a manual prealignment after their prior)
        self.pose_updates = PoseUpdates.from_params(p)  # the tolerance the adjuster publishes with
        self.graph = GraphRecord()
        # the window also waits (at most 10 x rejoin_wait_s) until the history is consistent: every scan the
        # block adjuster reports placed has its adjusted pose, and every scan with an adjusted pose its cloud.
        # On a loaded machine (CI) parts of the latched history came seconds after the rest, and a settled
        # scan without its pose or its cloud here was registered again
        self.rejoin = RejoinWindow(
            node_config(p).rejoin_wait_s,
            ready=lambda: False,  # set below, once the subscriptions exist
            complete=self._history_complete,
        )
        self.pub_reg = self.raw_publisher("registrations", qos=qos_latched(EVENTS_KEPT))
        self.pub_status = self.raw_publisher("status", qos=qos_latched(STATUS_KEPT))
        scans = self.raw_subscription("scans", self.on_scan, qos=qos_latched(SCANS_KEPT))
        self.raw_subscription("prealignment", self.on_prior, qos=qos_latched(EVENTS_KEPT))
        self.raw_subscription("prealignment_relative", self.on_relative_prior, qos=qos_latched(EVENTS_KEPT))
        self.raw_subscription("relative_poses", self.on_relative_pose, qos=qos_latched(SCAN_POSES_KEPT))
        self.create_timer(0.2, self.step)
        poses = self.raw_subscription("scan_poses", self.on_pose, qos=qos_latched(SCAN_POSES_KEPT))
        # the block adjuster and the ingest discovered: the window for their latched history opens only then
        # (one matched before the other left the scans out of a restarted node's history: all registered again)
        self.rejoin.ready = lambda: poses.get_publisher_count() > 0 and scans.get_publisher_count() > 0
        self.raw_subscription("status", self.on_network_status, qos=qos_latched(STATUS_KEPT))
        self.get_logger().info(f"ICP ready: voxel {self.voxel_size} m, {self.stage.max_neighbours} neighbours")

    def _history_complete(self) -> bool:
        placed = set(self.graph.adjuster) - self.graph.detached()
        return placed <= set(self.graph.adjusted) and set(self.graph.adjusted) <= set(self.clouds)

    def on_scan(self, m):
        self.rejoin.note()
        index = scan_index(m.header.frame_id)
        vc = reduced.from_msg(m, self.voxel_size)
        if vc.voxel_size != self.voxel_size and not self.stage.voxels:
            # scene_preset auto: the project voxel the ingest chose from the first scan (core/voxels/choice.py)
            self.voxel_size = vc.voxel_size
            self.stage.set_voxel(vc.voxel_size)
            self.get_logger().info(f"project voxel {vc.voxel_size} m (chosen by the ingest from the first scan)")
        self.clouds[index] = vc
        self.stage.add_scan(index, self.clouds[index])
        self.step()

    def on_prior(self, m):
        """A scan's prior; a new one for a scan registered already is the crew's manual prealignment
        (the prealignment node sends it): the scan is registered again from it (:meth:`_retry`). The
        count of distinct priors is the attempt's number (a rejoining node counts them again from the
        latched history, without re-running what the block adjuster already holds)."""
        self.rejoin.note()
        index, stamp, T, C = read_prior(m)
        old = self.priors.get(index)
        self.priors[index] = (stamp, T, C)
        self.prior_arrival.setdefault(index, time.monotonic())
        if old is not None and not (np.array_equal(old[1], T) and np.array_equal(old[2], C)):
            self.attempts[index] = self.attempts.get(index, 1) + 1
            if index in self.done and self.rejoin.closed:
                self.retries.append(index)
        self.step()

    def on_relative_prior(self, m):
        index, rel = read_relative_prior(m)
        self.relatives[index] = rel
        self.step()

    def on_relative_pose(self, m):
        self.stage.add_relative_covariance(*read_relative_pose(m))

    def on_pose(self, m):
        self.rejoin.note()
        index, T, C = read_scan_pose(m)
        self.graph.pose(index, T, C)
        if (
            self.rejoin.closed and index in self.stage.voxels and self.pose_updates.changed(index, T)
        ):  # moved poses only
            self.stage.anchor(index, T, C)  # C: its stationing accuracy
        if self.wait.placed_now(index):
            self.step()

    def on_network_status(self, m):
        """A scan the block adjuster detached (failed, registrations removed as blunders) is an island
        again: a scan registered only to it is not placed in the network by it (as offline)."""
        self.rejoin.note()
        records = M.read_diagnostics(m)
        self.graph.status(records)
        for index in detached_scans(records):
            if self.pose_updates.detached(index) and index in self.stage.refs and self.rejoin.closed:
                self.stage.islands.add(index)
        if self.wait.note_failures(records):
            self.step()

    def _previous_settled(self, index: int) -> bool:
        """Whether the latest scan registered before ``index`` is placed by the adjustment or known not to
        be (or the wait for it is over)."""
        earlier = [i for i in self.done if i < index]
        return self.wait.ready(max(earlier) if earlier else None, self.prior_arrival.get(index, 0.0))

    def _rejoin(self):
        """The scans the running graph already settled (see the module docstring), as references again."""
        detached = self.graph.detached()
        for index in sorted(set(self.clouds) & set(self.graph.adjusted)):
            T, C = self.graph.adjusted[index]
            self.pose_updates.changed(index, T)
            self.stage.anchor(index, T, C)
            self.done.add(index)
        for index in sorted(detached | self.wait.failed):
            if index in self.done:  # placed by the adjustment, then detached: an island where it is
                if index in detached:
                    self.pose_updates.detached(index)
                    self.stage.islands.add(index)
            elif index in self.clouds and index in self.priors:  # never placed: an island at its prior
                _, T, C = self.priors[index]
                self.stage.set_pose(index, T)
                self.stage.islands.add(index)
                self.stage.pose_covs[index] = np.asarray(C, float)
                self.wait.failed.add(index)
                self.done.add(index)
        if self.done:
            self.get_logger().info(
                f"rejoined the running graph: {len(self.done)} scans already settled "
                f"({len(self.stage.islands)} islands), {len(set(self.clouds) - self.done)} to register"
            )

    def _retry(self, index: int) -> None:
        """Scan ``index`` registered again from its new prior (RegistrationStage.retry, as app/session.py
        Session.retry): the outcome goes out as every outcome does, its records with the attempt's number
        (the block adjuster replaces the earlier attempt's registrations into the scan)."""
        stamp, T, C = self.priors[index]
        try:
            outcome = self.stage.retry(index, T, C, self.attempts.get(index, 2))
        except ValueError as e:  # the datum, a scan without a cloud: nothing changes
            self.get_logger().warning(f"manual prealignment not applied: {e}")
            return
        except Exception as e:  # never take the graph down
            self.get_logger().error(f"{scan_id(index)}: not registered again: {type(e).__name__}: {e}")
            self.pub_status(status_output(stamp, [registration_error_record(index, stamp, e)]).msg)
            return
        for p in outcome.pairs:
            self.get_logger().info(f"{p.name} (attempt {outcome.attempt}): {p.result.summary()}")
        if outcome.accepted:
            self.wait.failed.discard(index)
        _send_outcome(self, index, outcome, stamp)

    def step(self):
        """Register every scan that has both its cloud and its prior, in index order; first the scans to
        register again."""
        if not self.rejoin.closed:
            if not self.rejoin.closing():
                return  # the graph's latched history is still coming in
            self._rejoin()
        while self.retries:
            self._retry(self.retries.pop(0))
        for index in sorted(set(self.clouds) & set(self.priors) - self.done):
            if any(i < index and i not in self.done for i in self.clouds):
                break  # an earlier scan still waits for its prior
            if (
                self.relatives
                and index not in self.relatives
                and time.monotonic() - self.prior_arrival.get(index, 0.0) < self.wait_rel_s
            ):
                break  # the prealignment node sends relative priors: this one is on its way
            if not self._previous_settled(index):
                break  # the adjustment of the previous scan is on its way (the timer re-checks)
            self.done.add(index)
            stamp, T, C = self.priors[index]
            try:
                outcome = self.stage.register(index, T, C, self.relatives.get(index))
            except Exception as e:  # never take the graph down
                self.get_logger().error(f"{scan_id(index)}: {type(e).__name__}: {e}")
                self.pub_status(status_output(stamp, [registration_error_record(index, stamp, e)]).msg)
                self.wait.failed.add(index)
                continue
            for p in outcome.pairs:
                self.get_logger().info(f"{p.name}: {p.result.summary()}")
            if not outcome.datum and not outcome.accepted:
                self.wait.failed.add(index)
            _send_outcome(self, index, outcome, stamp)


def _send_outcome(node, index: int, outcome, stamp: int) -> None:
    """The messages of a registration outcome (app/records.py ``icp_outputs``) on /tls/registrations and
    /tls/network/status: a new scan's and a scan registered again alike."""
    for o in icp_outputs(index, outcome, stamp).outputs:
        (node.pub_reg if o.topic == "/tls/registrations" else node.pub_status)(o.msg)


def main(args=None):
    return run(IcpRegistrationNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
