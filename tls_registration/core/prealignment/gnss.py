"""GNSS in the prealignment (guide Table 1): the averaged fix of a setup as a position measurement in
the ENU frame of the :class:`~tls_registration.core.sensors.SiteReference`."""

from __future__ import annotations

import numpy as np
from scipy.stats import chi2

from tls_registration.core import geodesy
from tls_registration.core.sensors import GNSS_GBAS_FIX
from tls_registration.core.transforms import skew

from .inputs import SampleBuffer
from .kalman import ErrorStateKalman
from .levelling import CARRY_IDX
from .model import SensorModel
from .state import DEG, IO, IP, IPSI, N_STATES, FilterState, Rz, Z


def gnss_update(
    kf: ErrorStateKalman, model: SensorModel, gnss: SampleBuffer, st: FilterState, t0: int, t1: int, notes, sources
):
    """GNSS: the epochs of the window t0..t1 with the best fix status are averaged and weighted as ONE
    epoch with the reported covariance (errors at one setup are time-correlated: multipath).  The
    horizontal part is used only once the project heading ``psi`` is known to
    ``gnss_heading_gate_deg`` (compass) and the setup levelled, the vertical always.  In the ENU
    frame the first fix is the first scan's position; else the first fix initialises the project
    origin ``o``, later ones are measurements of it (innovation gate).  After a carry without IMU data
    (position unknown) the fix is the position.  Returns the setup's averaged
    fix (ENU, 3x3 covariance) when the filter used it, else None."""
    c = model.cfg
    t, x = gnss.window(t0, t1)
    if len(t) == 0:
        return None
    status = x[:, 12].astype(int)
    best = status.max()
    sel = status == best
    ref = (model.site_ref.lat_deg, model.site_ref.lon_deg, model.site_ref.h_m)
    enu = geodesy.llh_to_enu(x[sel, :3], ref)
    covs = x[sel, 3:12].reshape(-1, 3, 3)
    z = enu.mean(axis=0)
    Cz = covs.mean(axis=0)
    if not np.all(np.isfinite(Cz)) or np.min(np.linalg.eigvalsh(0.5 * (Cz + Cz.T))) <= 0:
        Cz = np.diag(np.asarray(c.gnss_default_sigma_m, float) ** 2)
        notes.append("GNSS without covariance: default sigma used")
    Cz = 0.5 * (Cz + Cz.T)
    name = "gnss_rtk" if best >= GNSS_GBAS_FIX else "gnss"
    R_ep = Rz(st.psi)  # R_enu_project
    levelled = st.P[6, 6] < (1.0 * DEG) ** 2 and st.P[7, 7] < (1.0 * DEG) ** 2
    h_known = st.psi_init and (levelled or st.enu) and st.P[IPSI, IPSI] < (c.gnss_heading_gate_deg * DEG) ** 2
    rows = np.arange(3) if h_known else np.array([2])
    if not h_known:
        notes.append("GNSS horizontal not used: project heading unknown (no compass / not levelled)")
    if not st.p_init and not st.enu and st.o_init and h_known:
        # the position is unknown (a carry without IMU data): the fix is the position, rotated into the
        # project frame by the heading psi, p = Rz(psi)^T (z - o), and its covariance that of the fix,
        # the origin's and psi's times the lever arm about the project origin
        # (dp = R^T (dz - do) - [z]x p dpsi).  An update linearised at the previous setup's position
        # instead would rotate it about the wrong lever arm: the position would come out at the fix's
        # 8 mm without psi's part (16 mm at 10 m from the origin with psi 2 deg uncertain), "known"
        # independently of psi, and the next fix would then measure psi against it.
        st.p = R_ep.T @ (z - st.o)
        J = np.zeros((3, N_STATES))
        J[:, IO] = -R_ep.T
        J[:, IPSI] = -skew(Z) @ st.p
        kf.augment(st, IP, st.p, J, R_ep.T @ Cz @ R_ep)
        st.p_init = True
        sources.append(name)
        return z, Cz
    if not st.p_init and st.enu:
        # ENU project frame, position unknown so far (first scan, or after a carry without IMU data):
        # the fix is the position
        st.p = z.copy()
        st.P[IP, :] = 0.0
        st.P[:, IP] = 0.0
        st.P[IP, IP] = Cz
        if st.X is not None:
            st.X[IP, :] = 0.0
        st.p_init = True
        sources.append(name)
        return z, Cz
    if not st.o_init:
        J = np.zeros((3, N_STATES))
        J[:, IP] = -R_ep
        J[:, IPSI] = -skew(Z) @ R_ep @ st.p
        st.o = z - R_ep @ st.p
        st.o_init = True
        if not h_known:  # the horizontal origin is unknown as long as the heading is
            Cz = Cz.copy()
            Cz[:2, :2] += np.eye(2) * c.undetermined_var_m2
        kf.augment(st, IO, st.o, J, Cz)
        sources.append(name)
        return z, Cz
    H = np.zeros((3, N_STATES))
    H[:, IO] = np.eye(3)
    H[:, IP] = R_ep
    H[:, IPSI] = skew(Z) @ R_ep @ st.p
    y = z - (st.o + R_ep @ st.p)
    H, y, Rm = H[rows], y[rows], Cz[np.ix_(rows, rows)]
    nis = kf.nis(st, y, H, Rm)
    if nis > chi2.ppf(c.gnss_gate_prob, len(rows)):
        # the fix and the carried position disagree beyond both their covariances: one of them is wrong, and
        # one fix cannot say which (multipath, or an IMU bias beyond its sigma). The fix is not used, and the
        # carry's states are inflated to cover it (levelling.py inflate_on_failed_test's rule: added
        # NIS/dof - 1 times): kept as it was, the carry stays stated at its own sigma, and the next fix
        # that is accepted reads its position error as a turn of the project heading psi
        # (campaign_profiles profile 268: 2.5 m off at a stated 1.2 m, then psi 5.8 deg off at 0.8)
        k = nis / len(rows)
        kf.inflate(st, CARRY_IDX, k)
        st.inflation = max(st.inflation, k)
        notes.append(
            f"GNSS rejected: {np.linalg.norm(y):.2f} m off the prediction (NIS {nis:.0f}): "
            f"the carry's covariance inflated x{k:.1f}"
        )
        return None
    kf.update(st, y, H, Rm)
    sources.append(name)
    return z, Cz
