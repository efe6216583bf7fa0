"""block_adjuster node: the periodic block adjustment of the whole network.

Subscribes /tls/prealignment (scans and their inclinometer roll/pitch), /tls/registrations (accepted
pairwise registrations), /tls/scans (reduced clouds, for the map), /tls/targets (the targets of each
scan, for the control-point check when ``control_points.file`` is set) and /tls/network/status (the other
stages' verdicts: failed scans, ICP reasons; and the prealignment's record of each prior with its project
frame and averaged GNSS fix, ``app.priors.prior_values``: in the ENU project frame the fixes enter the
adjustment; with ``prealignment.project_frame`` enu or auto in the shared params the datum waits for the
first scan's record, with the default first_scan it does not). After new registrations (checked every
``adjust_period_s``) it adjusts and publishes what changed on /tls/scan_poses (moved poses),
/tls/network/markers (changed markers) and /tls/network/status (changed statuses), every
``outputs.snapshot_every``-th adjustment and ``outputs.idle_flush_s`` after the last one the full snapshot
(every pose, DELETEALL + every marker, every status) with /tls/poses and /tls/map (io/outputs.py
OutputPolicy), and with each full snapshot, if ``output_dir`` is set, writes poses.json,
registrations.json and report.html there.

TF: with each full snapshot /tf_static (tf2_msgs/TFMessage, reliable + transient local, depth 1, as tf2_ros'
StaticTransformBroadcaster) carries project -> scan_NNNN for every placed scan, so RViz and Foxglove place
the /tls/scans clouds. tf2_msgs is not on PyPI: where it cannot be imported (the PyPI wheels) the node
says so once in its log and, with ``output_dir`` set, writes the latest /tf_static message to
``output_dir/tf_static.mcap`` instead (open it in Foxglove beside session.mcap); `process` always records
/tf_static in session.mcap (rosbags has the type).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ..app.priors import prior_from_values
from ..app.records import read_prior, read_registration, relative_pose_messages
from ..app.session import Session
from ..core.config import voxel_size_of
from ..core.scan import PLACED, registration_ends, registration_name, scan_index
from ..io import messages as M
from ..io import reduced, target_cloud
from ..io.bags import BagWriter
from ..io.qos import EVENTS_KEPT, SCANS_KEPT, STATUS_KEPT
from ..io.report import write_report
from ..io.results import write_json
from .common import (
    SCAN_POSES_KEPT,
    TARGETS_KEPT,
    TOPIC_KEYS,
    TlsNode,
    node_config,
    params_dict,
    qos_latched,
    run,
)
from .rejoin import RejoinWindow

#: how long the registrations of one ICP outcome wait for one whose /tls/registrations message is missing (s)
BATCH_HOLD_S = 5.0


class BlockAdjusterNode(TlsNode):
    def __init__(self):
        super().__init__("block_adjuster")
        p = params_dict(self)
        self.session = Session(p)  # only its network and map parts are used here
        self.voxel_size = voxel_size_of(p)
        self.output_dir = Path(node_config(p).output_dir) if node_config(p).output_dir else None
        self.priors: dict[int, tuple[int, np.ndarray, np.ndarray]] = {}
        self.regs: dict[str, tuple] = {}  # name -> (a, b, T, C) from /tls/registrations
        self.records: dict[str, dict] = {}  # registration name -> ICP status record
        self.record_batch: dict[str, int] = {}  # registration name -> the status message it came in (a count)
        self.batches = 0
        self.batch_time: dict[int, float] = {}  # status message count -> when it came in (monotonic)
        self.datum_pending: int | None = None
        self.entered: set[str] = set()
        self.inclination_added: set[int] = set()
        self.prior_values: dict[int, dict] = {}  # index -> the prealignment's status values of its prior
        self.gnss_added: set[int] = set()
        # the frame is decided by the prealignment node; wait for its record only when it may be ENU
        self.frame_may_be_enu = str((p.get("prealignment") or {}).get("project_frame", "first_scan")) != "first_scan"
        self.unregistered: set[int] = set()
        self.attempt_of: dict[int, int] = {}  # scan -> the latest attempt of its registration (records)
        self.superseded: dict[int, int] = {}  # scan -> the attempt whose predecessors left the network
        self.held = False  # registrations of an outcome held back (see _enter)
        self.deferred: list[int] = []  # reference scans of registrations not entered yet (not in the network)
        self.dirty = False
        self.last_update = time.monotonic()
        self.files_final = True  # the output_dir files are of the trailing snapshot (no update since)
        # /tls/map and /tls/poses go out with the full snapshots only (every outputs.snapshot_every-th
        # update, and outputs.idle_flush_s after the last one): the latest is kept (latched)
        self.pub = {k: self.raw_publisher(k, qos=qos_latched()) for k in ("poses", "map")}
        # a display (or any node) that joins a running graph gets the network at once, not at the next
        # adjustment: the markers and statuses are sent as changes between full snapshots, so the last
        # snapshot_every messages are kept (latched): the last full one and every change after it; and
        # the last SCAN_POSES_KEPT scan poses (the last full batch and the moved poses after it)
        kept = self.session.outputs.policy.snapshot_every
        self.pub["markers"] = self.raw_publisher("markers", qos=qos_latched(kept))
        self.pub["scan_poses"] = self.raw_publisher("scan_poses", qos=qos_latched(SCAN_POSES_KEPT))
        self.pub["status"] = self.raw_publisher("status", qos=qos_latched(kept))
        # the network's relative poses to the latest registered scan, before /tls/scan_poses (the
        # prealignment node publishes the next prior once that scan's pose is in): the ICP start
        self.pub["relative_poses"] = self.raw_publisher("relative_poses", qos=qos_latched(SCAN_POSES_KEPT))
        self.pub["tf_static"] = self._tf_publisher()
        # every input transient local: a restarted adjuster gets the whole network again from the stages'
        # latched history (nodes/rejoin.py) and adjusts once it is in (``rejoin_wait_s``)
        self.rejoin = RejoinWindow(node_config(p).rejoin_wait_s, ready=lambda: False)  # ready: below
        priors = self.raw_subscription("prealignment", self.on_prior, qos=qos_latched(EVENTS_KEPT))
        self.rejoin.ready = lambda: priors.get_publisher_count() > 0  # the prealignment is discovered
        self.raw_subscription("registrations", self.on_registration, qos=qos_latched(EVENTS_KEPT))
        self.raw_subscription("scans", self.on_scan, qos=qos_latched(SCANS_KEPT))
        self.raw_subscription("targets", self.on_targets, qos=qos_latched(TARGETS_KEPT))
        self.raw_subscription("status", self.on_status, qos=qos_latched(STATUS_KEPT))
        self.create_timer(node_config(p).adjust_period_s, self.tick)

    # ------------------------------------------------------------ inputs
    def on_prior(self, m):
        self.rejoin.note()
        index, stamp, T, C = read_prior(m)
        self.priors[index] = (stamp, T, C)
        absolute = self.prior_values.get(index, {}).get("prior_absolute") == "true"
        self.session.network.add_scan(index, stamp, T, C, absolute=absolute)
        self.dirty = True

    def on_scan(self, m):
        self.rejoin.note()
        index = scan_index(m.header.frame_id)
        vc = reduced.from_msg(m, self.voxel_size)
        self.session.follow_voxel(vc.voxel_size)  # scene_preset auto: the project voxel of the first scan
        self.session.centroids[index] = vc.centroids

    def on_targets(self, m):
        self.rejoin.note()
        if self.session.control is None:
            return
        self.session.add_targets(scan_index(m.header.frame_id), target_cloud.from_msg(m))
        self.dirty = True

    def on_registration(self, m):
        self.rejoin.note()
        a, b, T, C = read_registration(m)
        self.regs[registration_name(a, b)] = (a, b, T, C)
        self.dirty = True

    def on_status(self, m):
        self.rejoin.note()
        self.batches += 1
        self.batch_time[self.batches] = time.monotonic()
        for rec in M.read_diagnostics(m):
            stage = rec["hardware_id"]
            if stage == "block_adjuster":
                continue
            name, v = rec["name"], rec["values"]
            if stage == "field_display":  # the crew's request from the display: leave a registration out
                if v.get("action") == "exclude" and name.startswith("registration "):
                    self.session.network.exclude_registration(name, "excluded by the crew on the field display")
                    self.dirty = True
                continue
            if stage == "prealignment" and "project_frame" in v:
                self.prior_values[scan_index(name)] = dict(v)
                s = self.session.network.scans.get(scan_index(name))
                if s is not None:  # a manual prior: absolute (app/priors.py prior_values)
                    s.prior_absolute = v.get("prior_absolute") == "true"
            if name.startswith("registration "):
                self.records[name] = rec
                b = registration_ends(name)[1]
                self.attempt_of[b] = max(self.attempt_of.get(b, 1), _attempt(rec))
                self.record_batch[name] = self.batches
            elif v.get("status") == "failed":
                index = scan_index(name)
                if v.get("role") == "unregistered":  # may still be connected by a later scan
                    self.session.network.unregistered(index, int(v.get("stamp_ns", 0)), v.get("reason", ""))
                    self.unregistered.add(index)
                else:
                    self.session.network.fail_scan(index, int(v.get("stamp_ns", 0)), v.get("reason", rec["message"]))
            elif v.get("role") == "datum":
                self.datum_pending = scan_index(name)
            self.dirty = True

    # ------------------------------------------------------------ the adjustment
    def _enter(self):
        net = self.session.network
        if (
            self.datum_pending is not None
            and self.datum_pending in self.priors
            and net.datum_scan is None
            and (self.datum_pending in self.prior_values or not self.frame_may_be_enu)
        ):
            i = self.datum_pending
            _, T, C = self.priors[i]
            self.session.add_datum(i, T, prior_from_values(T, C, self.prior_values.get(i)))
            self.inclination_added.add(i)
            self.gnss_added.add(i)
        if net.datum_scan is None:
            return
        self.deferred = []
        # a scan registered again (the crew's manual prealignment): the earlier attempt's registrations
        # into it leave the network (as app/session.py Session.retry)
        for b, n in sorted(self.attempt_of.items()):
            if self.superseded.get(b, 1) < n:
                self.entered -= set(net.supersede_registrations(b))
                self.superseded[b] = n
        # the registrations of one ICP outcome (one status message) go in together, as offline
        # (Session.add_outcome): one whose /tls/registrations message is still on its way (another topic,
        # no order between them) holds back the others, so that no adjustment sees a part of an outcome
        # (for at most BATCH_HOLD_S: a record whose registration never comes does not block the rest)
        now = time.monotonic()
        incomplete = {
            self.record_batch.get(n)
            for n, r in self.records.items()
            if n not in self.entered
            and not (n in self.regs and _same_pose(self.regs[n][2], r))
            and _icp_status(r) != "rejected"
            and _attempt(r) >= self.attempt_of.get(registration_ends(n)[1], 1)  # not of a replaced attempt
        }
        incomplete = {b for b in incomplete if now - self.batch_time.get(b, now) < BATCH_HOLD_S}
        self.held = bool(incomplete)  # the timer looks again (the hold may run out with no new input)
        for name, rec in sorted(self.records.items()):
            if name in self.entered or self.record_batch.get(name) in incomplete:
                continue
            status = _icp_status(rec)
            a, b = registration_ends(name)
            n = _attempt(rec)
            if n < self.attempt_of.get(b, 1):
                continue  # of an attempt the newer one replaced
            if status == "rejected":
                net.add_registration(a, b, None, None, rec)
            elif name in self.regs and a in net.ba.poses and _same_pose(self.regs[name][2], rec):
                _, _, T, C = self.regs[name]
                Ta = net.ba.poses.get(a)
                net.add_registration(a, b, T, C, rec, T_b_initial=None if Ta is None else Ta @ T, replace_initial=n > 1)
                if b not in self.inclination_added and b in self.priors:
                    _, Tp, Cp = self.priors[b]
                    net.add_inclination(b, Tp, Cp, measured=self._levelled(b))
                    self.inclination_added.add(b)
            else:
                if name in self.regs:  # its reference scan is not in the network yet: after this adjustment
                    self.deferred.append(a)
                continue
            self.entered.add(name)
        # every scan with a prior carries its inclination (islands too: a later scan may connect them)
        for b in sorted(self.unregistered - self.inclination_added):
            if b in self.priors:
                _, Tp, Cp = self.priors[b]
                net.add_inclination(b, Tp, Cp, measured=self._levelled(b))
                self.inclination_added.add(b)
        # the GNSS fix of every scan in the network (ENU project frame only; a no-op otherwise)
        for b in sorted(self.inclination_added - self.gnss_added):
            if b in self.prior_values and b in self.priors:
                _, Tp, Cp = self.priors[b]
                pr = prior_from_values(Tp, Cp, self.prior_values[b])
                net.add_gnss(b, pr.gnss_enu, pr.gnss_cov)
                self.gnss_added.add(b)

    def _levelled(self, b: int):
        """Whether scan b's prior measured roll and pitch (its prealignment status values; None = unknown)."""
        return {"true": True, "false": False}.get(self.prior_values.get(b, {}).get("roll_pitch_measured"))

    def tick(self):
        if not self.rejoin.closed and not self.rejoin.closing():
            return  # a (re)started adjuster first takes in the graph's latched history
        if not self.dirty:
            # the trailing edge: the full snapshot (map, poses, files) once the updates have stopped
            if (
                (self.session.outputs.pending or not self.files_final)
                and self.session.state is not None
                and time.monotonic() - self.last_update >= self.session.outputs.policy.idle_flush_s
            ):
                try:
                    self.session.settle()  # the full adjustment after local ones
                    self.publish(full=True)
                except Exception as e:
                    self.get_logger().error(f"snapshot failed: {type(e).__name__}: {e}")
            return
        self.dirty = False
        self.last_update = time.monotonic()
        self.files_final = False
        try:
            self._enter()
            if self.session.network.datum_scan is None and not any(
                s.status == "failed" for s in self.session.network.scans.values()
            ):
                return
            self.session.adjust()  # control points entered first (role control), then the residual tables
            self.publish()
            # a registration whose reference scan this adjustment placed (a burst of inputs, a rejoin) is
            # entered at the next tick, not only when another input comes
            if any(a in self.session.network.ba.poses for a in self.deferred) or self.held:
                self.dirty = True
        except Exception as e:
            self.get_logger().error(f"adjustment failed: {type(e).__name__}: {e}")

    def _tf_publisher(self):
        """/tf_static live where tf2_msgs is importable, else the stated fallback (module docstring)."""
        try:
            return self.raw_publisher("tf_static", qos=qos_latched())
        except (ImportError, AttributeError) as e:
            where = self.output_dir / "tf_static.mcap" if self.output_dir is not None else None
            self.get_logger().warning(
                f"/tf_static not published live: tf2_msgs cannot be imported ({e}; it is not on PyPI, a system "
                "ROS 2 has it); "
                + (
                    f"the transforms project -> scan_NNNN go to {where}"
                    if where
                    else "set output_dir to get them in a file"
                )
            )

            def write(msg):
                if where is not None:
                    with BagWriter(where) as w:  # the latest full set (a static broadcaster's message)
                        w.write_msg("/tf_static", M.TF_MESSAGE, msg, self.get_clock().now().nanoseconds)

            return write

    def publish(self, full: bool | None = None):
        """The outputs of an adjustment (``full`` None: the changes, every ``outputs.snapshot_every``-th
        time the full snapshot) or the trailing full snapshot (``full`` True, no new adjustment). The
        files in ``output_dir`` are written with the full snapshots."""
        now = self.get_clock().now().nanoseconds
        if full is None:
            try:
                for m in relative_pose_messages(self.session.network, now, self.session.state):
                    self.pub["relative_poses"](m)
            except Exception as e:  # the ICP stage then starts from the absolute prior
                self.get_logger().warning(f"relative poses not published: {type(e).__name__}: {e}")
        for o in self.session.network_outputs(now, full):
            self.pub[TOPIC_KEYS[o.topic]](o.msg)
        last = self.session.outputs.last
        if last["full"] and self.output_dir is not None:
            # "final": written by the trailing snapshot (no adjustment since); a periodic full snapshot is
            # not final - `tls-registration run` waits for a final poses.json with every scan done
            write_json(self.output_dir / "poses.json", self.session.poses_json() | {"final": bool(full)})
            write_json(self.output_dir / "registrations.json", self.session.registrations_json())
            # without the cloud-to-cloud figures: seconds of CPU on the executor (the display shows them,
            # the offline command's report has them)
            write_report(self.output_dir / "report.html", self.session, link_figures_too=False)
        st = self.session.state
        n_ok = sum(1 for s in st.scans if s.status in PLACED)
        what = (
            f"full snapshot ({len(st.scans)} scans)"
            if last["full"]
            else f"{last['scan_poses']} poses, {last['markers']} markers, {last['status']} statuses changed"
        )
        if full:
            self.files_final = True
            self.get_logger().info(f"published the {what}")
        else:
            self.get_logger().info(
                f"adjusted: {n_ok}/{len(st.scans)} scans registered; {st.global_test.get('text', '')}; published {what}"
            )


def _attempt(rec: dict) -> int:
    """The attempt a pair record belongs to (core/registration/records.py ``pair_record``)."""
    try:
        return int(rec["values"].get("attempt", 1))
    except (TypeError, ValueError):
        return 1


def _same_pose(T: np.ndarray, rec: dict) -> bool:
    """Whether the /tls/registrations message ``T`` is the one of the pair record ``rec`` (its ``t_a_b_m``,
    0.1 um; a record without it: any). The two come on two topics, so a scan registered again may have
    the new record before the new message, or the reverse: each waits for its match."""
    t = rec["values"].get("t_a_b_m")
    if not t:
        return True
    try:
        return bool(np.allclose(np.asarray(T, float)[:3, 3], [float(x) for x in str(t).split()], atol=1e-6))
    except ValueError:
        return True


def _icp_status(rec: dict) -> str:
    return rec["values"].get("icp_status", rec["values"].get("status"))


def main(args=None):
    return run(BlockAdjusterNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
