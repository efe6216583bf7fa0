"""A georeferenced campaign: the ``courtyard_georef`` scene (RTK GNSS, sphere targets on poles surveyed as
control points) with its bag, its control points in a projected CRS and the params that make them the
datum (site reference + ``site.crs``, ENU project frame, ``control_points.role: control``).

The simulator's world frame is the ENU frame of the site reference, so the truth of every scan in the CRS
is PROJ's transform of its true origin (``truth_in_crs``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import yaml

from ..core.georeference import ProjectToCrs, crs_of
from .bag import write_campaign_bag
from .campaign import Campaign, simulate_campaign

__all__ = ["GeoreferencedRun", "georeferenced_campaign"]


@dataclass
class GeoreferencedRun:
    campaign: Campaign
    bag: Path
    params: Path
    control_points: Path
    crs: str

    def geo(self) -> ProjectToCrs:
        s = self.campaign.site
        return ProjectToCrs(crs_of(self.crs), (s.lat_deg, s.lon_deg, s.h_m))

    def truth_in_crs(self) -> np.ndarray:
        """(n, 3) true scanner origins in the CRS."""
        return self.geo().points(np.array([st.T_world_scanner[:3, 3] for st in self.campaign.setups]))


def georeferenced_campaign(
    out_dir: str | Path,
    n_setups: int | None = None,
    points_per_scan: int = 600_000,
    seed: int = 3,
    crs: str = "EPSG:25832",
    roles: dict | None = None,
    offsets: dict | None = None,
    params_base: str = "config/urban_outdoor.yaml",
    campaign: Campaign | None = None,
    control_points: bool = True,
    project_frame: str = "auto",
) -> GeoreferencedRun:
    """Simulate ``courtyard_georef`` (its first ``n_setups``), write the bag, the control points in ``crs``
    (``roles``: name -> 'control' / 'check'; ``offsets``: name -> (dE, dN, dU) m added to a point in the
    file, a blunder) and the params file. ``campaign``: one simulated before (its bag is written again);
    ``control_points`` False: the same params without them (the GNSS-only datum, for comparison);
    ``project_frame``: the prealignment's ('first_scan': the levelled first scan although the bag has GNSS,
    the control points then tie it to the site through their levelled transform)."""
    from ..io.params import load_params

    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    camp = campaign or simulate_campaign("courtyard_georef", seed=seed, points_per_scan=points_per_scan)
    if n_setups is not None:
        camp = camp.first(n_setups)
    bag = d / "georef.mcap"
    write_campaign_bag(camp, bag)
    cp = camp.write_control_points_csv(d / "control_points.csv", crs=crs, roles=roles)
    if offsets:
        lines = cp.read_text().splitlines()
        out = [lines[0]]
        for line in lines[1:]:
            f = line.split(",")
            if f[0] in offsets:
                f[1:4] = [f"{float(v) + dv:.4f}" for v, dv in zip(f[1:4], offsets[f[0]])]
            out.append(",".join(f))
        cp.write_text("\n".join(out) + "\n")
    p = load_params(params_base)
    p["site"] = asdict(camp.site) | {"crs": crs}
    p["prealignment"] = {**(p.get("prealignment") or {}), "project_frame": project_frame}
    if control_points:
        p["control_points"] = {"file": str(cp), "role": "control"}
    params = d / "georef.yaml"
    params.write_text(yaml.safe_dump({"/**": {"ros__parameters": p}}))
    return GeoreferencedRun(camp, bag, params, cp, crs)
