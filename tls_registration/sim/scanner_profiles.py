"""Scanner profiles of the simulator: named instruments and random ones drawn from wide ranges.

Our registration was tuned on one scanner model (the default :class:`ScannerConfig`, RIEGL VZ-like:
1.5 mm + 15 ppm range noise, 0.2 deg full sphere).  Real scanners differ by more than an order of
magnitude in noise and spacing and in their scan pattern, so the simulator offers profiles:

* named profiles (:data:`PROFILES`): values from the manufacturers' datasheets and published
  evaluations, quoted in each profile's ``source``.  Datasheets state "accuracy" (random + systematic)
  or "noise" / "precision" (random, usually 1 sigma on a bright Lambertian target); the simulator draws
  only the random part (there is no range bias in the model), so where a datasheet gives accuracy only
  the random part is taken as the smaller figure stated in ``source``;
* ``random`` (:func:`random_profile`): a profile drawn from the ranges of issue 18 - range noise
  0.5-20 mm (1 sigma at the profile's reference range 10 m, log-uniform), split into a constant and a
  range-proportional part (a + b r), an incidence-angle dependence, angular step 0.02-0.5 deg, and a
  full-sphere, half-sphere (front only) or multi-beam (16/32/64 rings) pattern.

Every profile states its noise model (:meth:`ScannerProfile.noise_model`, the same
:func:`~tls_registration.sim.scanner.range_sigma` the simulator draws from), so a benchmark can compare a
noise estimate made from the scan with the truth.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from .scanner import ScannerConfig, range_sigma

__all__ = [
    "ScannerProfile",
    "PROFILES",
    "BEAMS",
    "profile_names",
    "get_profile",
    "random_profile",
    "RANDOM_RANGES",
]


def _even(n: int, lo: float, hi: float) -> tuple[float, ...]:
    return tuple(float(x) for x in np.round(np.linspace(lo, hi, n), 3))


#: vertical beam angles (deg from horizontal) of the multi-beam lidars
BEAMS: dict[int, tuple[float, ...]] = {
    # Velodyne VLP-16 datasheet: 16 channels, -15 .. +15 deg, 2 deg apart
    16: _even(16, -15.0, 15.0),
    # Velodyne HDL-32E datasheet: 32 channels, -30.67 .. +10.67 deg (1.33 deg apart)
    32: _even(32, -30.67, 10.67),
    # Velodyne HDL-64E S2 manual: upper block 32 lasers +2 .. -8.33 deg (1/3 deg apart), lower block 32 lasers
    # -8.83 .. -24.33 deg (1/2 deg apart); the per-laser calibration values differ by a few hundredths
    64: _even(32, -8.33, 2.0) + _even(32, -24.33, -8.83),
}


@dataclass(frozen=True)
class ScannerProfile:
    """A named scanner: its :class:`ScannerConfig` and where its values come from."""

    name: str
    scanner: ScannerConfig
    description: str
    source: str
    reference_range_m: float = 10.0  # the range at which ``noise_at_reference_m`` is stated
    params: dict = field(default_factory=dict)  # the drawn parameters of a random profile

    @property
    def noise_at_reference_m(self) -> float:
        """1-sigma range noise at normal incidence at ``reference_range_m``."""
        return float(range_sigma(self.scanner, self.reference_range_m))

    def sigma(self, r, cos_inc=None):
        """The true 1-sigma range noise (m, along the ray) at range ``r`` (and incidence cosine)."""
        return range_sigma(self.scanner, r, cos_inc)

    def noise_model(self) -> dict:
        """The stated noise model (what a noise estimate is compared with)."""
        c = self.scanner
        return {
            "model": "sigma_range = (a + b r) (1 + c (1/cos(incidence) - 1)), 1/cos capped at 1/cos(80 deg)",
            "a_m": c.range_noise_a_m,
            "b_ppm": c.range_noise_b_ppm,
            "c_incidence": c.range_noise_incidence,
            "angular_noise_deg": c.angular_noise_deg,
            "reference_range_m": self.reference_range_m,
            "sigma_at_reference_m": self.noise_at_reference_m,
        }

    def summary(self) -> str:
        c = self.scanner
        dv, dh = c.angular_steps_deg()
        pat = {
            "sphere": f"full sphere, elevation {c.elev_min_deg:g}..{c.elev_max_deg:g} deg",
            "half_sphere": f"half sphere ({c.azimuth_span_deg:g} deg front), elevation {c.elev_min_deg:g}.."
            f"{c.elev_max_deg:g} deg",
            "multibeam": f"{len(c.beam_elevations_deg or ())} beams {min(c.beam_elevations_deg or (0,)):g}.."
            f"{max(c.beam_elevations_deg or (0,)):g} deg",
        }[c.pattern]
        return (
            f"{self.name}: {pat}, step {dv:.3g} x {dh:.3g} deg, range {c.min_range_m:g}-{c.max_range_m:g} m, "
            f"noise {1000 * c.range_noise_a_m:.2f} mm + {c.range_noise_b_ppm:.0f} ppm "
            f"(= {1000 * self.noise_at_reference_m:.2f} mm at {self.reference_range_m:g} m), incidence c "
            f"{c.range_noise_incidence:.2f}"
        )

    def to_dict(self) -> dict:
        d = asdict(self.scanner)
        return {
            "name": self.name,
            "description": self.description,
            "source": self.source,
            "noise_model": self.noise_model(),
            "scanner": d,
            "params": dict(self.params),
        }


_D = ScannerConfig()
PROFILES: dict[str, ScannerProfile] = {
    p.name: p
    for p in (
        ScannerProfile(
            "default",
            ScannerConfig(),
            "the simulator's default (RIEGL VZ-400-like pulsed TLS): every existing campaign uses it",
            "RIEGL VZ-400 datasheet: precision 3 mm at 100 m (1 sigma), accuracy 5 mm; 1.5 mm + 15 ppm gives 1.65 mm "
            "at 10 m and 3 mm at 100 m",
        ),
        ScannerProfile(
            "phase_scanner_5m",
            replace(
                _D,
                angular_step_deg=0.036,
                elev_min_deg=-60.0,
                min_range_m=0.6,
                max_range_m=70.0,
                range_noise_a_m=0.0004,
                range_noise_b_ppm=20.0,
                range_noise_incidence=0.5,
                angular_noise_deg=0.002,
            ),
            "phase-based TLS at short range (FARO Focus S 70 / Z+F IMAGER 5016 class): 0.5 mm at 5 m",
            "FARO Focus S 70 datasheet: range 0.6-70 m, ranging noise 0.3 mm (90 % reflectance) / 0.5 mm (10 %) "
            "at 10-25 m (raw, 1 sigma), vertical field of view 300 deg (-60..+90), 1/4 resolution = 0.036 deg; "
            "Z+F IMAGER 5016: range noise 0.25-0.4 mm rms at 10 m; phase ranging degrades at grazing incidence "
            "(Soudarissanane et al. 2011, ISPRS J. 66(4)): c = 0.5",
            reference_range_m=5.0,
        ),
        ScannerProfile(
            "pulsed_survey",
            replace(
                _D,
                angular_step_deg=0.05,
                elev_min_deg=-40.0,
                elev_max_deg=60.0,
                min_range_m=1.5,
                max_range_m=800.0,
                range_noise_a_m=0.002,
                range_noise_b_ppm=10.0,
                range_noise_incidence=0.3,
                angular_noise_deg=0.0005,
            ),
            "long-range pulsed survey TLS (RIEGL VZ-2000i class): 3 mm at 100 m, 100 deg vertical window",
            "RIEGL VZ-2000i datasheet: precision 3 mm, accuracy 5 mm at 100 m; vertical field of view 100 deg "
            "(+60 / -40 deg); minimum range 1.5 m; 2 mm + 10 ppm gives 2.1 mm at 10 m and 3 mm at 100 m",
        ),
        ScannerProfile(
            "compact_50m",
            replace(
                _D,
                angular_step_deg=0.115,
                elev_min_deg=-60.0,
                min_range_m=0.6,
                max_range_m=60.0,
                range_noise_a_m=0.004,
                range_noise_b_ppm=200.0,
                range_noise_incidence=0.5,
                angular_noise_deg=0.005,
            ),
            "compact imaging scanner (Leica BLK360 G1 class): 6 mm at 10 m, 14 mm at 50 m",
            "Leica BLK360 (G1) datasheet: 3D point accuracy 6 mm at 10 m, 8 mm at 20 m; range 0.6-60 m; field of "
            "view 360 x 300 deg; low density 20 mm at 10 m = 0.115 deg; 4 mm + 200 ppm fits both stated points "
            "(the datasheet gives accuracy only: the whole of it is taken as random noise, the pessimistic reading)",
        ),
        ScannerProfile(
            "robot_sick_half_sphere",
            replace(
                _D,
                pattern="half_sphere",
                azimuth_span_deg=180.0,
                angular_step_deg=0.25,
                elev_min_deg=-45.0,
                elev_max_deg=90.0,
                min_range_m=0.5,
                max_range_m=40.0,
                range_noise_a_m=0.012,
                range_noise_b_ppm=0.0,
                range_noise_incidence=0.3,
                angular_noise_deg=0.01,
                mixed_pixel_prob=0.5,
            ),
            "2-D SICK LMS1xx on a robot's pan unit, front half sphere: 12 mm noise, 0.25 deg",
            "SICK LMS111 / LMS151 datasheets: statistical error 12 mm (1 sigma), systematic error +-30 mm, angular "
            "resolution 0.25 / 0.5 deg, working range 0.5-20 m (LMS111) / 50 m (LMS151, 18 m at 10 % remission); "
            "the pan unit sweeps the scan plane over the front 180 deg",
        ),
        ScannerProfile(
            "mobile_multibeam_16",
            replace(
                _D,
                pattern="multibeam",
                beam_elevations_deg=BEAMS[16],
                angular_step_deg=0.2,
                min_range_m=1.0,
                max_range_m=100.0,
                range_noise_a_m=0.012,
                range_noise_b_ppm=100.0,
                range_noise_incidence=0.3,
                angular_noise_deg=0.01,
            ),
            "16-beam spinning lidar (Velodyne VLP-16 class) at 10 Hz: 0.2 deg azimuth step, 2 deg between rings",
            "Velodyne VLP-16 datasheet: 16 channels, -15..+15 deg, range 100 m, accuracy +-3 cm (typical), "
            "horizontal resolution 0.1-0.4 deg (0.2 deg at 10 Hz); the random part taken as 1.2 cm + 100 ppm "
            "(1.3 cm at 10 m, within the +-3 cm accuracy band)",
        ),
        ScannerProfile(
            "mobile_multibeam_32",
            replace(
                _D,
                pattern="multibeam",
                beam_elevations_deg=BEAMS[32],
                angular_step_deg=0.16,
                min_range_m=1.0,
                max_range_m=100.0,
                range_noise_a_m=0.008,
                range_noise_b_ppm=200.0,
                range_noise_incidence=0.3,
                angular_noise_deg=0.01,
            ),
            "32-beam spinning lidar (Velodyne HDL-32E class) at 10 Hz: 0.16 deg azimuth step, 1.33 deg rings",
            "Velodyne HDL-32E datasheet: 32 lasers, +10.67..-30.67 deg, range 80-100 m, accuracy < 2 cm (1 sigma "
            "at 25 m), 0.08-0.33 deg horizontal (0.16 deg at 10 Hz); 8 mm + 200 ppm gives 1.3 cm at 25 m",
        ),
        ScannerProfile(
            "mobile_multibeam_64",
            replace(
                _D,
                pattern="multibeam",
                beam_elevations_deg=BEAMS[64],
                angular_step_deg=0.17,
                min_range_m=1.0,
                max_range_m=120.0,
                range_noise_a_m=0.010,
                range_noise_b_ppm=150.0,
                range_noise_incidence=0.3,
                angular_noise_deg=0.01,
            ),
            "64-beam spinning lidar (Velodyne HDL-64E S2 class) at 10 Hz: 0.17 deg azimuth step",
            "Velodyne HDL-64E S2 manual: 64 lasers +2..-24.9 deg, range 120 m, accuracy < 2 cm (1 sigma), 0.09 deg "
            "at 5 Hz / 0.17 deg at 10 Hz; Glennie & Lichti 2010 (Remote Sensing 2(6)) measured planar fit "
            "residuals of about 1.5-2 cm after calibration: 10 mm + 150 ppm (1.15 cm at 10 m, 1.4 cm at 25 m)",
        ),
    )
}

#: the ranges ``random`` draws from (issue 18)
RANDOM_RANGES = {
    "noise_at_10m_mm": (0.5, 20.0),  # log-uniform: 1-sigma range noise at 10 m, normal incidence
    "range_part": (0.0, 0.6),  # share of the 10 m noise that is range-proportional (b * 10 m)
    "incidence_c": (0.0, 1.0),  # with probability 1/2, else 0 (no incidence dependence)
    "angular_step_deg": (0.02, 0.5),  # log-uniform (sphere / half sphere; multi-beam: its azimuth step)
    "pattern_weights": {"sphere": 0.5, "half_sphere": 0.25, "multibeam": 0.25},
    "beams": (16, 32, 64),
    "max_range_m": (40.0, 400.0),  # log-uniform
}


def profile_names() -> list[str]:
    """The named profiles and ``random``."""
    return [*PROFILES, "random"]


def get_profile(name: str, seed: int = 0) -> ScannerProfile:
    """The named profile, or ``random`` drawn with ``seed``; an unknown name is refused with the choices."""
    if name == "random":
        return random_profile(seed)
    try:
        p = PROFILES[name]
    except KeyError:
        raise ValueError(f"unknown scanner profile {name!r}: one of {', '.join(profile_names())}") from None
    return replace(p, scanner=replace(p.scanner))  # a copy: the caller may change it


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def random_profile(seed: int) -> ScannerProfile:
    """A profile drawn from :data:`RANDOM_RANGES` (deterministic for ``seed``): the noise at 10 m
    (log-uniform 0.5-20 mm) split into ``a`` and ``b``, an incidence dependence or none, the angular step
    (log-uniform 0.02-0.5 deg), the pattern (full sphere / front half sphere / multi-beam with 16, 32 or 64
    rings), the maximum range; the angular noise and mixed-pixel rate grow with the noise (cheaper
    instruments are worse in all of these)."""
    R = RANDOM_RANGES
    rng = np.random.default_rng([int(seed), 1818])
    s10 = _log_uniform(rng, *R["noise_at_10m_mm"]) * 1e-3
    f = float(rng.uniform(*R["range_part"]))
    a, b_ppm = s10 * (1.0 - f), s10 * f / 10.0 * 1e6
    c = float(rng.uniform(*R["incidence_c"])) if rng.random() < 0.5 else 0.0
    step = _log_uniform(rng, *R["angular_step_deg"])
    pats, w = zip(*R["pattern_weights"].items(), strict=True)
    pattern = str(rng.choice(pats, p=np.asarray(w) / sum(w)))
    max_range = float(round(_log_uniform(rng, *R["max_range_m"])))
    # angular noise: 0.0005 deg (survey TLS) .. 0.01 deg (robot / mobile lidar), growing with the range noise
    ang = float(np.clip(0.0005 * (s10 / 0.0015), 0.0005, 0.01))
    kw: dict = dict(
        angular_step_deg=step,
        range_noise_a_m=a,
        range_noise_b_ppm=b_ppm,
        range_noise_incidence=c,
        angular_noise_deg=ang,
        max_range_m=max_range,
        mixed_pixel_prob=float(rng.uniform(0.1, 0.5)),
        pattern=pattern,
    )
    params = {"noise_at_10m_mm": 1000 * s10, "range_part": f, "pattern": pattern}
    if pattern == "multibeam":
        n = int(rng.choice(R["beams"]))
        kw.update(beam_elevations_deg=BEAMS[n], min_range_m=1.0)
        params["beams"] = n
    else:
        kw.update(elev_min_deg=round(float(rng.uniform(-60.0, -30.0)), 1), elev_max_deg=90.0)
        if pattern == "half_sphere":
            kw["azimuth_span_deg"] = 180.0
    cfg = replace(_D, **kw)
    return ScannerProfile(
        f"random_{int(seed)}",
        cfg,
        f"random profile, seed {int(seed)}",
        "drawn from sim/scanner_profiles.py RANDOM_RANGES (issue 18's ranges)",
        params=params,
    )
