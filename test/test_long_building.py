"""The 1000-setup scene of issue 21 (sim/scenes/buildings.py): a long building whose campaign closes a loop
around every block; a few of its setups simulated register in sequence."""

import numpy as np

from tls_registration.app.offline import process_bag
from tls_registration.core.evaluation import evaluate
from tls_registration.io.results import read_poses
from tls_registration.sim.bag import read_truth, write_campaign_bag
from tls_registration.sim.campaign import simulate_campaign
from tls_registration.sim.scenes import list_scenes, load_scene


def test_the_campaign_goes_out_along_one_corridor_and_closes_loops_on_the_way_back():
    assert "long_building_1000" in list_scenes()
    sc = load_scene("long_building_1000")
    assert len(sc.setups) == 1000
    xy = np.array([(s.x, s.y) for s in sc.setups])
    assert xy[:, 0].max() - xy[:, 0].min() > 800  # a long building
    loops = [k for k, s in enumerate(sc.setups) if "loop closure" in s.note]
    assert len(loops) >= 30
    # each loop-closure setup stands in a cross corridor's north mouth, 6.5 m from that cross corridor's
    # middle setup of the way out, which is (but near the east end) hundreds of setups older
    mids = {round(s.x): k for k, s in enumerate(sc.setups) if s.note.endswith(", middle")}
    gaps = []
    for k in loops:
        j = mids[round(sc.setups[k].x)]
        assert k - j > 20 and np.hypot(*(xy[k] - xy[j])) < 7.0
        gaps.append(k - j)
    assert np.median(gaps) > 300


def test_the_first_setups_register(tmp_path):
    camp = simulate_campaign(load_scene("long_building", n_setups=4), seed=3, points_per_scan=15_000)
    bag = tmp_path / "lb.mcap"
    write_campaign_bag(camp, bag)
    s = process_bag(bag, tmp_path / "out", progress=False)
    assert s["registered"] == 4
    _, summ = evaluate(read_poses(tmp_path / "out" / "poses.json")["scans"], read_truth(bag))
    assert summ["max_translation_mm"] < 10.0
