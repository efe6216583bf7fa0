"""A scan the block adjustment detaches (its registrations removed as blunders) is fed back to the
prealignment and ICP stages: offline in Session._register, in the node graph through the adjuster's
/tls/network/status snapshot. Here the nodes' handlers are driven with a real DiagnosticArray."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from tls_registration.core.feedback import PoseUpdates, PreviousScanWait, detached_scans
from tls_registration.core.scan import status_record
from tls_registration.io import messages as M
from tls_registration.nodes.rejoin import GraphRecord, RejoinWindow


def snapshot(records):
    msg = M.diagnostic_array(1, records)
    return M.deserialize(M.serialize(msg, M.DIAGNOSTIC_ARRAY), M.DIAGNOSTIC_ARRAY)


RECORDS = [
    status_record("scan_0003", "failed", "detached: its registrations were removed as blunders", "block_adjuster", 1),
    status_record("scan_0004", "registered", "2 registrations", "block_adjuster", 1),
    status_record("scan_0005", "failed", "registration error", "icp_registration", 1),
    status_record("registration scan_0002->scan_0003", "failed", "removed", "block_adjuster", 1),
    status_record("scan_0007", "failed", "no registration accepted", "block_adjuster", 1),
]


def test_detached_scans_reads_only_the_adjusters_scan_records():
    assert detached_scans(M.read_diagnostics(snapshot(RECORDS))) == [3, 7]


def test_pose_updates_forget_a_detached_pose_once():
    pu = PoseUpdates()
    assert pu.changed(3, np.eye(4))
    assert pu.detached(3) and not pu.detached(3) and not pu.detached(7)
    assert pu.changed(3, np.eye(4))  # attached again: passed on again


class _Filter:
    def __init__(self):
        self.cleared = []

    def clear_registered_pose(self, index):
        self.cleared.append(index)
        return True


def test_prealignment_node_forgets_a_detached_scan():
    from tls_registration.nodes.prealignment import PrealignmentNode

    flushes = []
    fake = SimpleNamespace(
        rejoin=RejoinWindow(0),  # a node that has taken in the graph's history (nodes/rejoin.py)
        graph=GraphRecord(),
        rejoined=False,
        pose_updates=PoseUpdates(),
        filter=_Filter(),
        wait=PreviousScanWait(),
        flush=lambda: flushes.append(1),
    )
    fake.pose_updates.changed(3, np.eye(4))
    fake.pose_updates.changed(4, np.eye(4))
    PrealignmentNode.on_network_status(fake, snapshot(RECORDS))
    assert fake.filter.cleared == [3]  # 7 never had a pose passed on
    # every scan failed by any stage is no longer waited for by the next prior (not the registration)
    assert fake.wait.failed == {3, 5, 7} and len(flushes) == 1
    PrealignmentNode.on_network_status(fake, snapshot(RECORDS))
    assert fake.filter.cleared == [3]  # once per detachment
    assert len(flushes) == 1  # nothing new failed: no flush


def test_icp_node_makes_a_detached_reference_an_island():
    from tls_registration.nodes.icp import IcpRegistrationNode

    stage = SimpleNamespace(refs={3: object(), 4: object()}, islands=set())
    steps = []
    fake = SimpleNamespace(
        rejoin=RejoinWindow(0),  # a node that has taken in the graph's history (nodes/rejoin.py)
        graph=GraphRecord(),
        rejoined=False,
        pose_updates=PoseUpdates(),
        stage=stage,
        wait=PreviousScanWait(),
        step=lambda: steps.append(1),
    )
    for i in (3, 4):
        fake.pose_updates.changed(i, np.eye(4))
    IcpRegistrationNode.on_network_status(fake, snapshot(RECORDS))
    assert stage.islands == {3}
    # every scan failed by any stage gets no adjusted pose for now: the next registration does not wait
    assert fake.wait.failed == {3, 5, 7} and len(steps) == 1


def test_icp_node_waits_for_the_adjustment_of_the_previous_scan():
    """Scan 6 (cloud and prior in) is registered only once scan 5, registered before it, is placed by
    the block adjuster (on /tls/scan_poses) or reported failed: as offline, where the adjustment after
    scan 5 comes before the registration of scan 6."""
    import time

    from tls_registration.nodes.icp import IcpRegistrationNode

    registered = []
    outcome = SimpleNamespace(datum=False, pairs=[], accepted=True, reason="")
    stage = SimpleNamespace(
        register=lambda i, T, C, rel: registered.append(i) or outcome, voxels={5: 1, 6: 1}, anchor=lambda *a: None
    )

    def fake_node():
        f = SimpleNamespace(
            rejoin=RejoinWindow(0),  # a node that has taken in the graph's history (nodes/rejoin.py)
            graph=GraphRecord(),
            rejoined=False,
            clouds={5: 1, 6: 1},
            priors={6: (1, np.eye(4), np.eye(6))},
            done={5},
            relatives={},
            wait_rel_s=5.0,
            wait=PreviousScanWait(1e9),
            prior_arrival={6: time.monotonic()},
            retries=[],
            stage=stage,
            pose_updates=PoseUpdates(),
            pub_reg=lambda m: None,
            pub_status=lambda m: None,
            get_logger=lambda: SimpleNamespace(info=lambda *_: None, error=lambda *_: None),
        )
        f._previous_settled = lambda i: IcpRegistrationNode._previous_settled(f, i)
        f.step = lambda: IcpRegistrationNode.step(f)
        return f

    fake = fake_node()
    IcpRegistrationNode.step(fake)
    assert registered == []  # scan 5's adjusted pose is not in yet
    from tls_registration.io import messages as M

    IcpRegistrationNode.on_pose(fake, M.odometry(1, "project", "scan_0005", np.eye(4), np.eye(6)))
    assert registered == [6] and 6 in fake.done
    # the same once scan 5 is reported failed instead
    registered.clear()
    fake = fake_node()
    IcpRegistrationNode.on_network_status(fake, snapshot([r for r in RECORDS if r["name"] == "scan_0005"]))
    assert 5 in fake.wait.failed and registered == [6]
    # and, without either, once wait_for_previous_s is over
    registered.clear()
    fake = fake_node()
    fake.wait.wait_s = 0.0
    IcpRegistrationNode.step(fake)
    assert registered == [6]


def test_prealignment_node_does_not_wait_for_a_failed_previous_scan():
    """The prior of scan 6 waits for scan 5's registered pose; once scan 5 is reported failed it is
    published at once (not after wait_for_previous_s of dead reckoning)."""
    import time

    from tls_registration.core.prealignment import Prealigner
    from tls_registration.nodes.prealignment import PrealignmentNode

    published, pre = [], Prealigner()
    fake = SimpleNamespace(
        rejoin=RejoinWindow(0),  # a node that has taken in the graph's history (nodes/rejoin.py)
        graph=GraphRecord(),
        rejoined=False,
        pending={6: (1, time.monotonic())},
        seen=[5, 6],
        published={},
        last_flush=time.monotonic(),
        awake_since=time.monotonic(),
        held=None,
        rejoin_pending=False,
        _data_ready=lambda *a: True,  # the scan's still window is over (test_stillness.py tests that wait)
        wait=PreviousScanWait(1e9),
        sensors=SimpleNamespace(prior=lambda i, st: published.append(i) or pre.prior_for_scan(i, st)),
        pub_rel=lambda m: None,
        pub=lambda m: None,
        pub_status=lambda m: None,
        get_logger=lambda: SimpleNamespace(info=lambda *_: None, error=lambda *_: None),
    )
    PrealignmentNode.flush(fake)
    assert published == []  # scan 5 is neither registered nor failed yet
    fake.wait.failed.add(5)
    PrealignmentNode.flush(fake)
    assert published == [6] and not fake.pending


def test_block_adjuster_writes_a_final_snapshot_once_the_updates_stop():
    """The trailing full snapshot (the one whose poses.json says final, which `tls-registration run`
    waits for) goes out idle_flush_s after the last adjustment - also when that adjustment was itself a
    periodic full snapshot (nothing pending), whose files said final: false - and only once."""
    import time

    from tls_registration.nodes.adjuster import BlockAdjusterNode

    calls, settled = [], []
    outputs = SimpleNamespace(pending=False, policy=SimpleNamespace(idle_flush_s=0.5))
    fake = SimpleNamespace(
        rejoin=RejoinWindow(0),  # a node that has taken in the graph's history (nodes/rejoin.py)
        graph=GraphRecord(),
        rejoined=False,
        dirty=False,
        files_final=False,
        last_update=time.monotonic() - 1.0,
        session=SimpleNamespace(outputs=outputs, state=object(), settle=lambda: settled.append(True)),
        get_logger=lambda: SimpleNamespace(error=lambda *_: None),
    )

    def publish(full=None):
        calls.append(full)
        fake.files_final = bool(full)

    fake.publish = publish
    BlockAdjusterNode.tick(fake)
    # the trailing snapshot is the full adjustment's (after local ones: core/adjustment/local_adjustment.py)
    assert calls == [True] and fake.files_final and settled == [True]
    BlockAdjusterNode.tick(fake)
    assert calls == [True]  # nothing new: no second trailing snapshot
    fake.files_final, fake.last_update = False, time.monotonic()
    BlockAdjusterNode.tick(fake)
    assert calls == [True]  # an update just now: wait for idle_flush_s


def test_a_scan_placed_by_its_prior_is_detached_and_not_waited_for():
    """A scan the adjuster places by its prior only (flagged, value placed_by 'prior') gets no adjusted pose:
    the stages detach it and the next prior / registration do not wait for it."""
    rec = status_record("scan_0008", "flagged", "placed by prior: ...", "block_adjuster", 1, {"placed_by": "prior"})
    records = M.read_diagnostics(snapshot(RECORDS + [rec]))
    assert detached_scans(records) == [3, 7, 8]
    from tls_registration.core.feedback import failed_scans

    assert 8 in failed_scans(records)
