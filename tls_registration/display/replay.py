"""A recorded session (session.mcap) read into the field display's state, in this process and
deterministically: what a display that followed the run live would show at its end (for the docs'
screenshots and the tests on the demo bag). The /tls/* topics go in as the node feeds them."""

from __future__ import annotations

from pathlib import Path

from ..io import messages as M
from ..io import pointcloud2, reduced
from ..io.bags import BagReader
from .slices import ScanClouds
from .state import DisplayState


def load(session: Path) -> tuple[DisplayState, ScanClouds]:
    """The display's state and kept scans after every /tls/* message of a recorded session."""
    st, clouds = DisplayState(), ScanClouds()
    for m in BagReader(session):
        if not m.topic.startswith("/tls/"):
            continue
        msg = m.decode()
        if m.topic == "/tls/network/status":
            st.on_status(M.read_diagnostics(msg))
        elif m.topic in ("/tls/scan_poses", "/tls/prealignment"):
            stamp, _, child, T, C = M.read_odometry(msg)
            (st.on_scan_pose if m.topic == "/tls/scan_poses" else st.on_prior)(stamp, child, T, C)
        elif m.topic == "/tls/map":
            st.on_map(pointcloud2.decode(msg)[0])
        elif m.topic == "/tls/scans":
            vc = reduced.from_msg(msg, 0.05)
            clouds.put(msg.header.frame_id, M.stamp_ns(msg.header), vc.centroids)
    with st.lock:
        poses = dict(st.poses)
    st.on_link_figures({(a, b): clouds.link_figures(a, b, poses) for a, b in st.links_to_measure()})
    return st, clouds
