"""Prealignment: a prior pose with an honest 6x6 covariance for every new scan, from whatever sensors the
scanner has (guide section 5.3, Table 1).

Filter
------
An error-state Kalman filter (:mod:`.kalman`: the linear algebra of every prediction and update is
filterpy's ``KalmanFilter`` with the Joseph-form update) over a nominal state (:mod:`.state`)

=========  ==========================================================================================
``R, p``   scanner pose in the project frame (``T_project_scan``), ``v`` its velocity
``bg``     gyro bias (body, includes nothing of the earth rate), ``sf`` gyro scale factors
``ba``     accelerometer bias (body); its horizontal part is what limits levelling
``psi``    heading of the project frame in ENU (``R_enu_project = Rz(psi)``), from the compass/GNSS
``o``      ENU position of the project origin (initialised by the first GNSS fix)
``hb``     barometric height of the project origin (initialised by the first pressure reading)
=========  ==========================================================================================

The 23 error states are ``dp, dv, dtheta (parent frame), dbg, dba, dsf, dpsi, do, dhb``; the pose part uses
the project convention of :mod:`tls_registration.core.transforms` (``R_true = Exp(dtheta) R``).  The
noise model and the site's reference fields are :mod:`.model`, the settings :mod:`.config`.

Per scan (``prior_for_scan``, :mod:`.prealigner`), with all samples up to the scan's end added
(:mod:`.inputs`):

1. the carry since the previous scan (:mod:`.carry`): still parts are found from the IMU (gyro /
   specific-force deviation) and skipped, the moving part is integrated strapdown (earth rate
   compensated) with the error covariance propagated in 0.1 s blocks; without IMU data the motion is
   unknown (``unknown_*`` process noise, position stays at the previous pose);
2. the still window (arrival .. scan end, :mod:`.levelling`): zero-velocity update, the mean specific
   force (tilt and accelerometer bias), the mean angular rate (gyro bias);
3. the compass (mean field direction, :mod:`.compass`), after the disturbance tests: field magnitude
   and dip against :class:`SiteReference`, and the innovation gate;
4. GNSS (:mod:`.gnss`): epochs of the window with a usable fix are averaged and weighted as ONE epoch
   with the reported covariance (errors at one setup are time-correlated: multipath); the horizontal
   part is used only once the project heading ``psi`` is known (compass), the vertical always; after a
   carry without IMU data the fix is the position (rotated by ``psi``, with its lever arm);
5. the barometer (:mod:`.barometer`): mean pressure -> standard-atmosphere height (a drift random walk
   is modelled).

Project frame (``project_frame``): ``first_scan`` (default) = the levelled first scan, its yaw 0 by
definition, ``psi`` and ``o`` estimated; ``enu`` = the local ENU frame of the :class:`SiteReference`:
``psi = 0`` and ``o = 0`` exactly known, the first scan's position unknown until its GNSS fix (then = the
averaged fix with its covariance) and its yaw unknown until the compass (the nominal yaw is first set by a
throw-away levelling + compass pass so the filter is linearised near the truth); ``auto`` = ``enu`` when a
SiteReference is given and the first scan has a usable GNSS fix. Each :class:`Prior` (:mod:`.prior`) says
its ``frame`` and carries the averaged GNSS fix the filter used (``gnss_enu``, ``gnss_cov``, ENU of the
SiteReference, antenna = scanner origin) for the block adjustment.

``set_registered_pose`` is a pose measurement on the state of that scan (:mod:`.feedback`: less the
information of the scan's own inclination); later scans are then re-processed from it (their sensor data
is kept), so the next prior is relative to the registered pose.  ``set_manual_prior`` replaces the pose
(and its covariance) of that scan.

Determined components: a component of the prior is *determined* when its sigma is below
``determined_sigma_m`` / ``determined_sigma_deg``; the others get ``undetermined_var_*`` in the output
covariance (their correlations zeroed) and ICP must search them.
"""

from .config import PROJECT_FRAMES, PrealignmentConfig
from .feedback import inclination_variance
from .prealigner import Prealigner
from .prior import Prior, manual_retry_prior
from .state import N_STATES

__all__ = [
    "PrealignmentConfig",
    "Prior",
    "Prealigner",
    "N_STATES",
    "inclination_variance",
    "PROJECT_FRAMES",
    "manual_retry_prior",
]
