"""The per-scan file cache (io/scan_store.py): a mapping on disk with only the working set in memory, and
`process` through it gives the same result files as with everything in memory."""

import numpy as np
import pytest

from tls_registration.app import session as session_module
from tls_registration.app.offline import process_bag
from tls_registration.io.scan_store import ScanStore
from tls_registration.sim.bag import write_campaign_bag
from tls_registration.sim.campaign import simulate_campaign


def test_store_keeps_the_working_set_and_reads_the_rest_from_disk(tmp_path):
    st = ScanStore(tmp_path / "c", "voxels", keep=2)
    assert not (tmp_path / "c").exists()  # nothing written before the first object
    for i in range(5):
        st[i] = {"points": np.full((10, 3), float(i))}
    assert len(st) == 5 and list(st) == [0, 1, 2, 3, 4] and 3 in st and 7 not in st
    assert len(st._hot) == 2 and st.reads == 0
    assert float(st[0]["points"][0, 0]) == 0.0 and st.reads == 1  # left the working set: read back
    assert float(st[0]["points"][0, 0]) == 0.0 and st.reads == 1  # now in it
    del st[1]
    assert 1 not in st and not (tmp_path / "c" / "voxels_000001.pkl").exists()
    with pytest.raises(KeyError):
        st[1]
    st.remove()
    assert not (tmp_path / "c").exists() and len(st) == 0
    with pytest.raises(ValueError, match="keep"):
        ScanStore(tmp_path, "x", keep=0)


def test_process_through_a_one_scan_working_set_equals_all_in_memory(tmp_path, monkeypatch):
    camp = simulate_campaign("two_rooms", seed=7, points_per_scan=15_000).first(3)
    bag = tmp_path / "three.mcap"
    write_campaign_bag(camp, bag)
    s0 = process_bag(bag, tmp_path / "mem", progress=False, scan_cache=False)
    made = []

    def tiny(folder, name, keep):  # every other scan read back from its file
        made.append(ScanStore(folder, name, keep=1))
        return made[-1]

    monkeypatch.setattr(session_module, "ScanStore", tiny)
    s1 = process_bag(bag, tmp_path / "disk", progress=False, scan_cache=True)
    assert s0["registered"] == s1["registered"] == 3
    assert sum(st.reads for st in made) > 0 and sum(st.writes for st in made) >= 3 + 3
    for f in ("poses.json", "registrations.json"):
        assert (tmp_path / "mem" / f).read_bytes() == (tmp_path / "disk" / f).read_bytes(), f
    assert not (tmp_path / "disk" / ".scan_cache").exists()  # removed at the end
