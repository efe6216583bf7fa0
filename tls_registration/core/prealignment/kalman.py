"""The linear algebra of the error-state Kalman filter: every prediction and update is filterpy's
``KalmanFilter`` (the Joseph-form update) on the error state, which is then injected into the nominal
state and reset to zero.  The cross-covariance ``X`` with a cloned predecessor pose is carried through
every prediction (``Phi X``) and update (``(I - K H) X``)."""

from __future__ import annotations

import numpy as np
from filterpy.kalman import KalmanFilter

from tls_registration.core.transforms import exp_so3

from .state import IBA, IBG, IHB, IO, IP, IPSI, ISF, ITH, IV, N_STATES, POSE_IDX, FilterState


class ErrorStateKalman:
    """Predictions, updates, the innovation test and the initialisation of a state block, on a
    :class:`~.state.FilterState` in place."""

    def __init__(self):
        self.kf = KalmanFilter(dim_x=N_STATES, dim_z=1)

    def predict(self, st: FilterState, Phi: np.ndarray, Q: np.ndarray) -> None:
        """P <- Phi P Phi^T + Q (and X <- Phi X); the uninitialised blocks stay zero."""
        kf = self.kf
        kf.x = np.zeros((N_STATES, 1))
        kf.P = st.P
        kf.predict(F=Phi, Q=Q)
        st.P = 0.5 * (kf.P + kf.P.T)
        if st.X is not None:
            st.X = Phi @ st.X
        self.mask_uninit(st)

    @staticmethod
    def mask_uninit(st: FilterState) -> None:
        """Zero the rows and columns of the blocks not initialised yet (origin ``o``, height ``hb``)."""
        for ok, idx in ((st.o_init, IO), (st.hb_init, IHB)):
            if not ok:
                st.P[idx, :] = 0.0
                st.P[:, idx] = 0.0
                if st.X is not None:
                    st.X[idx, :] = 0.0

    @staticmethod
    def nis(st: FilterState, y: np.ndarray, H: np.ndarray, Rm: np.ndarray) -> float:
        """Normalised innovation squared y^T (H P H^T + R)^-1 y, for the gates."""
        S = H @ st.P @ H.T + Rm
        return float(y @ np.linalg.solve(S, y))

    def update(self, st: FilterState, y: np.ndarray, H: np.ndarray, Rm: np.ndarray) -> None:
        """The update with innovation ``y`` = z - h(x), Jacobian ``H`` and noise ``Rm``, injected."""
        kf = self.kf
        kf.x = np.zeros((N_STATES, 1))
        kf.P = st.P
        kf.update(np.asarray(y, float).reshape(-1, 1), R=np.atleast_2d(Rm), H=np.atleast_2d(H))
        dx = kf.x[:, 0]
        st.P = 0.5 * (kf.P + kf.P.T)
        if st.X is not None:
            st.X = st.X - kf.K @ (np.atleast_2d(H) @ st.X)  # (I - K H) X
        self.inject(st, dx)

    @staticmethod
    def inject(st: FilterState, dx: np.ndarray) -> None:
        """Correct the nominal state by the error-state estimate ``dx`` (rotation: Exp(dtheta) R)."""
        st.p = st.p + dx[IP]
        st.v = st.v + dx[IV]
        st.R = exp_so3(dx[ITH]) @ st.R
        st.bg = st.bg + dx[IBG]
        st.ba = st.ba + dx[IBA]
        st.sf = st.sf + dx[ISF]
        st.psi = float(st.psi + dx[IPSI])
        if st.o_init:
            st.o = st.o + dx[IO]
        if st.hb_init:
            st.hb = float(st.hb + dx[IHB])

    @staticmethod
    def inflate(st: FilterState, idx, k: float) -> None:
        """Raise the covariance of the states ``idx`` to ``k`` >= 1 times their own by ADDING ``(k - 1)``
        times their block (an error the model did not have, independent of every other state and of the
        cloned predecessor: their cross-covariances stay).  Adding never creates information in any
        direction (``P' >= P``); scaling the rows and columns instead (``D P D``) keeps the correlations
        with the states left out while their variances grow, and so claims a combination of them known
        that was not: with the scanner's yaw inflated and the project heading ``psi`` not,
        ``psi + yaw / sqrt(k)`` would look determined, and the next GNSS fix or compass, which measure
        ``psi + yaw``, would then pin ``psi`` down to a few hundredths of a degree it does not have
        (campaign_profiles profile 31: 1.1 deg off at a stated 0.05)."""
        k = max(float(k), 1.0)
        if k > 1.0:
            i = np.arange(N_STATES)[idx]
            st.P[np.ix_(i, i)] += (k - 1.0) * st.P[np.ix_(i, i)]

    @staticmethod
    def augment(st: FilterState, idx, value, J: np.ndarray, Rm: np.ndarray) -> None:
        """Initialise an uninitialised state block as ``value`` = z - h(x): P_ss = J P J^T + R."""
        JP = J @ st.P
        idx_arr = np.arange(N_STATES)[idx]
        st.P[idx_arr, :] = JP
        st.P[:, idx_arr] = JP.T
        st.P[np.ix_(idx_arr, idx_arr)] = JP @ J.T + Rm
        if st.X is not None:
            st.X[idx_arr, :] = J @ st.X

    @staticmethod
    def pose_override(st: FilterState, T: np.ndarray, C: np.ndarray) -> None:
        """Replace the pose by ``T`` with covariance ``C``, uncorrelated with the rest (a manual prior)."""
        st.R, st.p = T[:3, :3].copy(), T[:3, 3].copy()
        st.P[POSE_IDX, :] = 0.0
        st.P[:, POSE_IDX] = 0.0
        st.P[np.ix_(POSE_IDX, POSE_IDX)] = C
        if st.X is not None:
            st.X[POSE_IDX, :] = 0.0  # an override is independent of the predecessor
