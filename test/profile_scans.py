"""The scans of a scanner-profile campaign as the scanner-profile bench ingests them (test_basin_check,
test_restart_cover): simulated with ``random_profile(k)``'s scanner at 30,000 rays, the points rounded to
float32 as the campaign bag stores them, through the ingest of a params file."""

from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent


def profile_scans(profile: int, scene_name: str, n_setups: int, seed: int, params_name: str, indices=None):
    """(params, campaign, ingest results of the scans ``indices`` (all when None)) of the first ``n_setups``
    setups of ``scene_name`` under scanner profile ``profile``, with config/``params_name``."""
    from tls_registration.core.ingest import ScanIngest
    from tls_registration.io.params import load_params
    from tls_registration.sim.campaign import simulate_campaign
    from tls_registration.sim.scanner_profiles import random_profile
    from tls_registration.sim.scenes import load_scene

    scanner = replace(random_profile(profile).scanner, points_per_scan=30_000)
    scene = load_scene(scene_name)
    camp = simulate_campaign(replace(scene, setups=scene.setups[:n_setups]), seed=seed, scanner=scanner)
    params = load_params(REPO / "config" / params_name)
    ing = ScanIngest(params)
    out = []
    for i in range(len(camp.scans)) if indices is None else indices:
        s = camp.scans[i]
        s.points = s.points.astype(np.float32).astype(np.float64)
        out.append(ing.process(s))
    return params, camp, out
