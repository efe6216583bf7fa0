"""The live graph computes what `process` computes (issue 22: the node graph and the offline command run
the same code; a live run is a function of the bag's data, not of message timing). The demo cut is
replayed through `tls-registration run` at 10x and every scan's pose must equal the offline result within
0.1 mm and 0.001 deg, with the same status. Before the still windows were taken from the data
(core/sensors.py ``StillnessTracker.window_end``) two live runs of this bag differed by 1-3 mm."""

import pytest
from supervision import Run, domain, pose_differences, poses_of, transport_losses

pytestmark = [pytest.mark.filterwarnings("ignore:module 'sre_:DeprecationWarning"), pytest.mark.slow]


def test_a_live_replay_equals_process(demo_cut, tmp_path):
    bag, offline = demo_cut
    # a second run only when the first one's prealignment lost sensor samples in transport (its priors say
    # "IMU gap": the graph did not receive the bag's data); a second loss fails, with the notes
    for attempt in (1, 2):
        out = tmp_path / f"out{attempt}"
        run = Run(bag, out, domain(7), rate=10.0)
        try:
            rc = run.wait(600)
        finally:
            run.stop()
        assert rc == 0, run.text[-3000:]
        live = poses_of(out)
        assert list(live) == list(offline)
        assert all(s in ("registered", "flagged") for s, _ in offline.values())
        diff = pose_differences(live, offline)
        worst = (max(d[0] for d in diff.values()), max(d[1] for d in diff.values()))
        same = {k: s for k, (s, _) in live.items()} == {k: s for k, (s, _) in offline.items()}
        same = same and len(diff) == len(offline) and worst[0] <= 0.1 and worst[1] <= 0.001
        if same or not transport_losses(out):
            break
    assert same, (worst, diff, live, transport_losses(out))
