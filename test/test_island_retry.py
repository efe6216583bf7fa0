"""A scan placed by its prior only (an island: its registrations failed) is re-tried against the network
as new scans arrive (issue 23): once a new scan is registered, the islands that overlap it are
registered against it, and the pair goes to the block adjustment like any other."""

import numpy as np
from test_icp import errors, pose, room_scene, scan

from tls_registration.app.records import icp_outputs
from tls_registration.core import transforms as tf
from tls_registration.core.registration import RegistrationStage
from tls_registration.core.voxels import reduce


def test_island_joins_through_a_later_scan():
    sc = room_scene("a")
    P = [pose(1.5, 1.5, 1.5, 10), pose(2.5, 2.0, 1.5, 80), pose(4.5, 3.0, 1.4, 150), pose(3.0, 1.8, 1.5, 200)]
    V = [reduce(scan(sc, T, 40_000, seed=k), 0.05, viewpoint=np.zeros(3)) for k, T in enumerate(P)]
    st = RegistrationStage({"network": {"max_neighbours": 1, "min_accepted": 1, "global_search": False}}, 0.05)
    original = st._register_chosen

    def broken_link(index, *a, **k):  # scan 2's registrations fail when it comes in (a broken link)
        return {} if index == 2 else original(index, *a, **k)

    st._register_chosen = broken_link
    rng = np.random.default_rng(0)
    cov = np.diag([0.1**2] * 3 + [np.radians(0.05) ** 2] * 2 + [np.radians(2) ** 2])
    outs, priors = [], []
    for k in range(4):
        st.add_scan(k, V[k])
        T_prior = tf.boxplus(P[k], np.r_[rng.normal(0, 0.05, 2), 0, 0, 0, np.radians(1)]) if k else P[0]
        priors.append(T_prior)
        outs.append(st.register(k, T_prior, cov if k else np.eye(6) * 1e-10))
    assert not outs[2].accepted and 2 in st.islands and np.allclose(st.poses[2], priors[2])
    assert [(p.a, p.b) for p in outs[3].accepted] == [(1, 3)]  # scan 3 did not register to the island itself
    (retry,) = outs[3].retries
    assert (retry.a, retry.b, retry.start) == (3, 2, "island retry") and retry.result.accepted
    dt, dr = errors(retry.result.T, tf.inv(P[3]) @ P[2])
    assert dt < 0.002 and dr < 0.02, (dt, dr)
    assert retry.result.reasons[0].startswith("island retry: scan_0002")
    # it goes out like any registration: Odometry scan_0003 -> scan_0002 and its status record
    io = icp_outputs(3, outs[3], 3)
    assert [r["name"] for r in io.pair_records] == [
        "registration scan_0001->scan_0003",
        "registration scan_0003->scan_0002",
    ]
    odo = [o.msg for o in io.outputs if o.topic == "/tls/registrations"]
    assert [o.child_frame_id for o in odo] == ["scan_0003", "scan_0002"]
    # tried once per pair: a later registration of scan 3's neighbours does not repeat it
    assert (2, 3) in st._retried
