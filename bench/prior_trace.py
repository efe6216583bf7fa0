"""Every prior of an offline run against the truth: where a campaign goes wrong, find the first prior
that lied (issue 23).

    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST .venv/bin/python bench/prior_trace.py BAG OUT [--params FILE]

Runs ``app/offline.py process_bag`` on a simulated bag (its truth on /truth) and logs, for each scan as the
prior is made: the end of its still window (seconds after the scan's stamp, from the IMU stream as it
arrived), and the relative prior against the true relative pose - error, stated sigma (norms of the
position parts) and the largest error over the 6 axes in units of its own sigma (``zmax``). Prints one line
per scan and writes OUT/prior_trace.json. A still window much shorter than the scan, or a ``zmax`` above 5,
is where to look.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tls_registration.app import sensor_feed  # noqa: E402
from tls_registration.app.offline import process_bag  # noqa: E402
from tls_registration.core.transforms import delta, inv  # noqa: E402
from tls_registration.sim.bag import read_truth  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("bag")
    ap.add_argument("out")
    ap.add_argument("--params", default=str(Path(__file__).resolve().parent.parent / "config" / "small_interior.yaml"))
    a = ap.parse_args(argv)
    truth = {int(k): np.asarray(v) for k, v in read_truth(a.bag).items()}
    made = sensor_feed.SensorFeed.prior
    log: list[dict] = []

    def traced(self, index, stamp_ns):
        end = self.stillness.still_end(stamp_ns, self._next_start(stamp_ns))
        pr = made(self, index, stamp_ns)
        row = {"scan": index, "still_s": None if end is None else (end - stamp_ns) / 1e9}
        if getattr(pr, "T_relative", None) is not None and index in truth and pr.relative_to in truth:
            d = delta(inv(truth[pr.relative_to]) @ truth[index], pr.T_relative)
            sig = np.sqrt(np.maximum(np.diag(pr.relative_cov), 1e-30))
            row.update(
                relative_to=int(pr.relative_to),
                err_mm=float(np.linalg.norm(d[:3]) * 1e3),
                sigma_mm=float(np.linalg.norm(sig[:3]) * 1e3),
                zmax=float(np.max(np.abs(d) / sig)),
            )
        log.append(row)
        print(json.dumps(row), flush=True)
        return pr

    sensor_feed.SensorFeed.prior = traced
    try:
        process_bag(a.bag, a.out, params_file=a.params, progress=False)
    finally:
        sensor_feed.SensorFeed.prior = made
    Path(a.out, "prior_trace.json").write_text(json.dumps(log, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
