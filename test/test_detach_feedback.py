"""A scan the block adjustment detaches (its registrations removed as blunders) is fed back to the
prealignment and ICP stages: offline in Session._register, in the node graph through the adjuster's
/tls/network/status snapshot. Here the nodes' handlers are driven with a real DiagnosticArray."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from tls_registration.core.pipeline import PoseUpdates, detached_scans
from tls_registration.core.scan import status_record
from tls_registration.io import messages as M


def snapshot(records):
    msg = M.diagnostic_array(1, records)
    return M.deserialize(M.serialize(msg, M.DIAGNOSTIC_ARRAY), M.DIAGNOSTIC_ARRAY)


RECORDS = [status_record("scan_0003", "failed", "detached: its registrations were removed as blunders", "block_adjuster", 1),
           status_record("scan_0004", "registered", "2 registrations", "block_adjuster", 1),
           status_record("scan_0005", "failed", "registration error", "icp_registration", 1),
           status_record("registration scan_0002->scan_0003", "failed", "removed", "block_adjuster", 1),
           status_record("scan_0007", "failed", "no registration accepted", "block_adjuster", 1)]


def test_detached_scans_reads_only_the_adjusters_scan_records():
    assert detached_scans(M.read_diagnostics(snapshot(RECORDS))) == [3, 7]


def test_pose_updates_forget_a_detached_pose_once():
    pu = PoseUpdates()
    assert pu.changed(3, np.eye(4))
    assert pu.detached(3) and not pu.detached(3) and not pu.detached(7)
    assert pu.changed(3, np.eye(4))      # attached again: passed on again


class _Filter:
    def __init__(self):
        self.cleared = []

    def clear_registered_pose(self, index):
        self.cleared.append(index)
        return True


def test_prealignment_node_forgets_a_detached_scan():
    from tls_registration.nodes.prealignment import PrealignmentNode
    flushes = []
    fake = SimpleNamespace(pose_updates=PoseUpdates(), filter=_Filter(), failed=set(),
                           flush=lambda: flushes.append(1))
    fake.pose_updates.changed(3, np.eye(4))
    fake.pose_updates.changed(4, np.eye(4))
    PrealignmentNode.on_network_status(fake, snapshot(RECORDS))
    assert fake.filter.cleared == [3]                  # 7 never had a pose passed on
    # every scan failed by any stage is no longer waited for by the next prior (not the registration)
    assert fake.failed == {3, 5, 7} and len(flushes) == 1
    PrealignmentNode.on_network_status(fake, snapshot(RECORDS))
    assert fake.filter.cleared == [3]                  # once per detachment
    assert len(flushes) == 1                           # nothing new failed: no flush


def test_icp_node_makes_a_detached_reference_an_island():
    from tls_registration.nodes.icp import IcpRegistrationNode
    stage = SimpleNamespace(refs={3: object(), 4: object()}, islands=set())
    fake = SimpleNamespace(pose_updates=PoseUpdates(), stage=stage)
    for i in (3, 4):
        fake.pose_updates.changed(i, np.eye(4))
    IcpRegistrationNode.on_network_status(fake, snapshot(RECORDS))
    assert stage.islands == {3}


def test_prealignment_node_does_not_wait_for_a_failed_previous_scan():
    """The prior of scan 6 waits for scan 5's registered pose; once scan 5 is reported failed it is
    published at once (not after wait_for_previous_s of dead reckoning)."""
    import time
    from tls_registration.core.prealignment import Prealigner
    from tls_registration.nodes.prealignment import PrealignmentNode
    published, pre = [], Prealigner()
    fake = SimpleNamespace(pending={6: (1, time.monotonic())}, seen=[5, 6], registered=set(),
                           failed=set(), wait_s=1e9,
                           sensors=SimpleNamespace(prior=lambda i, st: published.append(i) or pre.prior_for_scan(i, st)),
                           pub_rel=lambda m: None, pub=lambda m: None, pub_status=lambda m: None,
                           get_logger=lambda: SimpleNamespace(info=lambda *_: None, error=lambda *_: None))
    PrealignmentNode.flush(fake)
    assert published == []                              # scan 5 is neither registered nor failed yet
    fake.failed.add(5)
    PrealignmentNode.flush(fake)
    assert published == [6] and not fake.pending
