"""Ground truth of a campaign: where each setup stood and when, as the simulator's parts share it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Setup:
    """One scanner setup.

    T_world_scanner: true pose of the scanner frame in the site's east-north-up frame (metres).
    t_start_ns / t_end_ns: the scan's acquisition interval (scanner at rest, plus a settle time before).
    sky_open: GNSS is available here. mag_disturbance_T: extra field (world frame, tesla) from steel
    near this setup (zero when clean).
    """

    T_world_scanner: np.ndarray
    t_start_ns: int
    t_end_ns: int
    sky_open: bool = False
    mag_disturbance_T: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rtk: bool = False
