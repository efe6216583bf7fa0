"""The targets of one scan on ``/tls/targets``: a PointCloud2 with one point per extracted target.

Fields: x, y, z (centre, float64, scan frame, m), cxx, cxy, cxz, cyy, cyz, czz (float64, the centre's
covariance, m^2), kind (uint8: 1 flat, 2 sphere, see core/targets.py), n_points (uint32), radius and rms
(float32, m). Frame id = the scan id, stamp = the source PointCloud2's stamp; a scan without targets
gets an empty cloud (so the receiver knows the scan was searched). Published by scan_ingest (and the
offline command) for every ingested scan; the block adjuster matches them to the control points.
"""

from __future__ import annotations

import numpy as np

from ..core.targets import Target
from . import messages, pointcloud2

_COV = (("cxx", 0, 0), ("cxy", 0, 1), ("cxz", 0, 2), ("cyy", 1, 1), ("cyz", 1, 2), ("czz", 2, 2))


def to_msg(stamp_ns: int, scan_id: str, targets: list[Target]):
    n = len(targets)
    c = np.array([t.centre for t in targets], float).reshape(n, 3)
    attrs = {}
    for name, a, b in _COV:
        attrs[name] = np.array([t.covariance[a, b] for t in targets], np.float64)
    attrs["kind"] = np.array([t.kind for t in targets], np.uint8)
    attrs["n_points"] = np.array([t.n_points for t in targets], np.uint32)
    attrs["radius"] = np.array([t.radius for t in targets], np.float32)
    attrs["rms"] = np.array([t.rms for t in targets], np.float32)
    return messages.pointcloud(stamp_ns, scan_id, c, attrs, xyz_dtype=np.float64)


def from_msg(msg) -> list[Target]:
    if int(msg.width) * int(msg.height) == 0:
        return []
    f = pointcloud2.decode_fields(msg)
    out = []
    for i in range(len(f["x"])):
        C = np.empty((3, 3))
        for name, a, b in _COV:
            C[a, b] = C[b, a] = float(f[name][i])
        out.append(
            Target(
                np.array([f["x"][i], f["y"][i], f["z"][i]], float),
                C,
                int(f["kind"][i]),
                int(f["n_points"][i]),
                float(f["radius"][i]),
                float(f["rms"][i]),
            )
        )
    return out
