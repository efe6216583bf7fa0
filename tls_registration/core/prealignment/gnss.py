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
    origin ``o``, later ones are measurements of it (innovation gate), linearised at the posterior
    (:func:`_iterated_innovation`).  Returns the setup's averaged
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
    if not st.p_init:
        # ENU project frame, position unknown so far (first scan): the fix is the position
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
    Rm = Cz[np.ix_(rows, rows)]
    y, H = _iterated_innovation(st, z, rows, Rm)
    nis = kf.nis(st, y, H, Rm)
    if nis > chi2.ppf(c.gnss_gate_prob, len(rows)):
        notes.append(f"GNSS rejected: {np.linalg.norm(y):.2f} m off the prediction (NIS {nis:.0f})")
        return None
    kf.update(st, y, H, Rm)
    sources.append(name)
    return z, Cz


def _measurement(p: np.ndarray, psi: float, o: np.ndarray):
    """h = o + Rz(psi) p (the scanner's ENU position) and its Jacobian on the error state."""
    R_ep = Rz(psi)
    H = np.zeros((3, N_STATES))
    H[:, IO] = np.eye(3)
    H[:, IP] = R_ep
    H[:, IPSI] = skew(Z) @ R_ep @ p
    return o + R_ep @ p, H


def _iterated_innovation(st: FilterState, z: np.ndarray, rows: np.ndarray, Rm: np.ndarray, n_iter: int = 5):
    """The GNSS innovation and Jacobian linearised at the posterior (an iterated EKF update, Gauss-Newton on
    the MAP): ``h = o + Rz(psi) p`` is bilinear in the heading and the position, and its heading
    Jacobian ``[z]x Rz(psi) p`` is the lever arm of the position about the project origin.  After a carry
    whose motion is unknown (an IMU gap) the nominal position is the previous setup's, far from where the
    fix puts it: linearised there, the update moves the position onto the fix with the fix's sigma and no
    correlation with the heading (the lever arm it is rotated about being wrong), so the project-frame
    position would look known independently of ``psi``, and the next fix would then 'measure' ``psi``
    against it to a few hundredths of a degree.  Relinearised at the updated position, the position
    keeps the heading's uncertainty times its lever arm.  Returns (y, H) of the last linearisation, in
    the prior's error coordinates: y = z - h(x_i) + H_i dx_i (dx_i = x_i - x_0), so that the standard
    update with (y, H) gives the iterate's correction; with a good nominal position one iteration is the
    EKF's."""
    P = st.P
    dx = np.zeros(N_STATES)
    for _ in range(n_iter):
        h, H = _measurement(st.p + dx[IP], st.psi + dx[IPSI], st.o + dx[IO])
        H = H[rows]
        y = (z - h)[rows] + H @ dx
        S = H @ P @ H.T + Rm
        dx_new = P @ H.T @ np.linalg.solve(S, y)
        done = np.linalg.norm(dx_new[IP] - dx[IP]) < 1e-4 and abs(dx_new[IPSI] - dx[IPSI]) < 1e-7
        dx = dx_new
        if done:
            break
    h, H = _measurement(st.p + dx[IP], st.psi + dx[IPSI], st.o + dx[IO])
    H = H[rows]
    return (z - h)[rows] + H @ dx, H
