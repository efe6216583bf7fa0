"""The barometer of the prealignment (guide Table 1): a setup's height from its mean static pressure."""

from __future__ import annotations

import numpy as np
from scipy.stats import chi2

from tls_registration.core import geodesy

from .inputs import SampleBuffer
from .kalman import ErrorStateKalman
from .model import SensorModel
from .state import IHB, N_STATES, FilterState


def baro_update(
    kf: ErrorStateKalman, model: SensorModel, baro: SampleBuffer, st: FilterState, t0: int, t1: int, notes, sources
) -> None:
    """The barometer: the window's mean pressure as a standard-atmosphere height, h = hb + p_z (the
    barometric height ``hb`` of the project origin random-walks: the weather's drift); the first
    reading initialises ``hb``, later ones pass an innovation gate."""
    c = model.cfg
    t, x = baro.window(t0, t1)
    if len(t) == 0:
        return
    p0 = model.site_ref.sea_level_pa
    pa = float(x[:, 0].mean())
    h = float(geodesy.height_from_pressure(pa, p0))
    var_pa = x[:, 1]
    dhdp = float(geodesy.dheight_dpressure(pa, p0))
    var_h = (float(var_pa.mean()) * dhdp**2 / len(t) if np.all(var_pa > 0) else 1.0) + c.baro_floor_m**2
    if not st.hb_init:
        J = np.zeros((1, N_STATES))
        J[0, 2] = -1.0
        st.hb = h - st.p[2]
        st.hb_init = True
        kf.augment(st, [IHB], st.hb, J, np.array([[var_h]]))
        return
    H = np.zeros((1, N_STATES))
    H[0, 2] = 1.0
    H[0, IHB] = 1.0
    y = np.array([h - (st.hb + st.p[2])])
    Rm = np.array([[var_h]])
    if kf.nis(st, y, H, Rm) > chi2.ppf(0.999, 1):
        notes.append(f"barometer rejected: {y[0]:+.1f} m off the prediction")
        return
    kf.update(st, y, H, Rm)
    sources.append("barometer")
