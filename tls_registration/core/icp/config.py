"""The ICP's settings (:class:`ICPConfig`) and the prior test's chi-square bound."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from ..config import check_choice, load_section, section_dict
from ..config_ranges import ICP_RANGES
from ..voxels import PRESETS

CHI2_6DOF_999 = 22.4577  # chi-square 6 dof, p = 0.999
#: the lengths that scale with the voxel (:meth:`ICPConfig.at_voxel`)
VOXEL_LENGTHS = (
    "coarse_max_distance",
    "max_correspondence_distance",
    "correlation_length",
    "freespace_margin_m",
    "perturb_translation_m",
    "weak_min_sigma_m",
)


@dataclass
class ICPConfig:
    """Settings of :func:`register`.  Defaults are the small interior preset (5 cm voxels);
    :meth:`preset` scales every length with the Table 2 voxel size.

    voxel_size: fine voxel (m) of source samples and target planes.
    coarse_factor: coarse stage voxel = coarse_factor x voxel_size (0 = no coarse stage).
    coarse_max_distance: first correspondence distance of the coarse stage (m) - must exceed the
        expected start error (translation + rotation x range).
    coarse_iterations, max_iterations: Gauss-Newton iterations per stage.
    max_correspondence_distance: first correspondence distance of the fine stage (m).
    noise_m: 1-sigma range noise of the scanner (m); reference for the RMS test, kernel floor, plane
        thickness limits, surface bias and the search tolerances. None (default): measured, the pair's
        noise from both scans' own data (core/noise.py ``pair_noise``); a value overrides the measurement
        (a value more than 3 x from it is reported with the registration).
    max_samples: source samples used (random subset of the planar source voxels).
    min_target_points, max_planarity: a target voxel becomes a plane with >= this many points and
        surface variation <= this.  min_source_points, max_source_planarity: same for samples.
    normal_cos_min: minimum cos between the (scanner-oriented) sample and plane normals of a
        correspondence; opposite normals (the far face of a thin wall) never match.
    kernel_sigmas: Geman-McClure scale in robust sigmas (1.4826 MAD).
    tol_translation_m, tol_rotation_rad: convergence when a step is below both.
    correlation_length: cell edge (m): ``inflation`` counts the cells holding a correspondence as the
        effective number of observations; ``surface_bias`` takes the centroid offsets within one cell
        (and normal direction) as common (0.5 m = 10 voxels at 5 cm).
    min_correspondences, min_overlap, max_rms_factor, max_freespace_fraction, freespace_margin_m,
        prior_chi2: failure thresholds (see the package docstring and :mod:`.acceptance`).
    prior_reject: a result that disagrees with the prior beyond its covariance is rejected (True:
        the prior's covariance is honest, so the ICP slid into a wrong minimum) or only flagged.
    soft_accept: a registration failing only the RMS test or the free-space test (up to twice its
        limit) is kept, flagged, when it agrees with its prior (a ``prior_cov`` is needed) and the re-run
        test from ``perturb_runs`` perturbed starts finds no other pose: real scans disagree beyond
        their noise (motion, calibration, a changed scene) at the right pose too. False: rejected.
    prior_in_solution: with a ``prior_cov``, the prior enters the Gauss-Newton and the covariance as
        an observation (a direction the data do not determine keeps the prior and its sigma).
    min_support: a translation direction determined by fewer matched planes facing it
        (``|n.u| >= 0.5``) is reported as weakly determined (e.g. one corridor end wall).
    min_support_solve: with fewer than this many, the solver does not move along that direction
        at all (it keeps the start / the prior) and the data give it no information.
    perturb_check, perturb_translation_m, perturb_rotation_deg, perturb_runs: re-run test.
    weak_ratio, weak_min_sigma_m: weak-direction test: the ratio on the textbook (information) shape,
        the floor (0.5 mm at 5 cm voxels) on the correlation-inflated textbook sigma (the ``inflation``
        model's, whichever model states the covariance: what counts as weak does not change with it).
    covariance_model: ``surface_bias`` (default: textbook + the derived surface-bias term,
        :func:`~.covariance.surface_bias_covariance`, raised to the inflated one along weak
        directions) or ``inflation`` (``n / n_eff`` x the textbook covariance, n_eff = cells of
        ``correlation_length`` holding a correspondence); see the package docstring, and
        docs/BENCHMARKS.md for what each gives.  Neither changes a solution.
    bias_patches: the surface-bias term's patches (a common offset each): ``strips`` (default: a
        strip of the surface along which its level in the voxel grid is constant, e.g. a wall's
        full height) or ``cells`` (cubes of edge >= ``correlation_length``, for comparison).
    seed: random seed of the sample subset and the perturbations.
    """

    voxel_size: float = 0.05
    coarse_factor: float = 4.0
    coarse_max_distance: float = 1.5
    coarse_iterations: int = 25
    max_iterations: int = 25
    max_correspondence_distance: float = 0.2
    noise_m: float | None = None
    max_samples: int = 20000
    min_target_points: int = 4
    max_planarity: float = 0.04
    min_source_points: int = 4
    max_source_planarity: float = 0.04
    normal_cos_min: float = 0.8
    kernel_sigmas: float = 3.0
    tol_translation_m: float = 5e-5
    tol_rotation_rad: float = 5e-6
    correlation_length: float = 0.5
    min_correspondences: int = 100
    min_overlap: float = 0.1
    max_rms_factor: float = 3.0
    max_freespace_fraction: float = 0.05
    freespace_margin_m: float = 0.15
    prior_chi2: float = CHI2_6DOF_999
    prior_reject: bool = True
    soft_accept: bool = True
    prior_in_solution: bool = True
    min_support: int = 30
    min_support_solve: int = 10
    perturb_check: bool = False
    perturb_translation_m: float = 0.03
    perturb_rotation_deg: float = 0.5
    perturb_runs: int = 2
    weak_ratio: float = 2.5
    weak_min_sigma_m: float = 0.0005
    covariance_model: str = "surface_bias"
    bias_patches: str = "strips"
    seed: int = 0

    @classmethod
    def preset(cls, name: str, **overrides) -> ICPConfig:
        """Config for a Table 2 scene preset; every length scales with the voxel size."""
        return cls.at_voxel(PRESETS[name], **overrides)

    @classmethod
    def at_voxel(cls, v: float, **overrides) -> ICPConfig:
        """Config at the voxel ``v`` (m): every length scaled by ``v / 0.05`` from the defaults (the small
        interior preset), as :meth:`preset` for a Table 2 voxel."""
        s = v / 0.05
        base = cls()
        cfg = cls(voxel_size=v, **{k: getattr(base, k) * s for k in VOXEL_LENGTHS})
        for k, val in overrides.items():
            setattr(cfg, k, val)
        return cfg

    @classmethod
    def from_dict(cls, d: dict | None, base: ICPConfig | None = None) -> ICPConfig:
        """From a dict (e.g. YAML); an optional ``preset`` key selects the base preset (else ``base``, else
        the defaults). Unknown keys, wrong types and values out of range raise
        :class:`~tls_registration.core.config.ConfigError`."""
        d = section_dict(d, "icp")
        name = d.pop("preset", None)
        if name:
            check_choice("icp.preset", name, tuple(PRESETS))
            base = cls.preset(name)
        return load_section(cls, d, "icp", base=base, rules=ICP_RANGES, extra_keys=("preset",))

    def to_dict(self) -> dict:
        return asdict(self)
