"""Scan ingest stage: a decoded scan -> filtered -> voxel-reduced, with a status and reason always;
the retro-reflective targets (core/targets.py) are extracted from its kept bright points. A PointCloud2
as it comes in is checked and decoded by app/ingest.py ``CloudIngest``, which hands the scan to this stage."""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from . import parallel
from .config import NON_NEGATIVE, POSITIVE, SceneConfig, load_keys, section_dict
from .filters import FILTER_NAMES, FilterConfig, check_filtered, filter_codes, filter_report, kept_attributes
from .icp.config import ICPConfig
from .noise import NoiseConfig, ScanNoise, estimate_noise, point_spacing
from .scan import Scan, ScanStatus
from .surface_directions import one_plane_reason, too_few_surfaces_reason
from .targets import Target, TargetConfig, extract_targets
from .voxels import (
    PRESETS,
    VoxelChoice,
    VoxelCloud,
    choose_voxel,
    extent_preset,
    packable_extent_m,
    reduce,
    sampling_of,
    scan_extent,
)


@dataclass
class IngestResult:
    scan: Scan  # filtered; status FAILED with a reason if unusable
    reduced: VoxelCloud | None  # None when failed
    seconds: float
    # points kept by the filters; ``scan`` holds them (points, attributes) only with the ingest
    # parameter ``keep_points: true`` (the reduced scan is what the stages use), else none
    n_kept: int | None = None
    keep: np.ndarray | None = None  # (N,) mask over the input points: kept by the filters
    targets: list[Target] = field(default_factory=list)  # scan frame (core/targets.py)
    rejected_targets: list[dict] = field(default_factory=list)  # bright clusters that are no target, with reasons
    noise: ScanNoise | None = None  # the scan's measured range noise and point spacing (core/noise.py)
    # scene_preset auto (core/voxels/choice.py): the voxel this scan alone would take, and the record's words
    # on the voxel it was reduced at (the project's, decided from the first scan)
    voxel: VoxelChoice | None = None
    voxel_note: str = ""

    @property
    def kept(self) -> int:
        return len(self.scan) if self.n_kept is None else self.n_kept

    @property
    def ok(self) -> bool:
        return self.scan.status != ScanStatus.FAILED


def _finite_rows(p: np.ndarray) -> np.ndarray:
    return np.isfinite(p[:, 0]) & np.isfinite(p[:, 1]) & np.isfinite(p[:, 2])


def _kept_mask(code: np.ndarray, bad: np.ndarray | None) -> tuple[np.ndarray, int]:
    """(mask of the points the filters keep, their number); ``bad`` points are never kept (also
    with the invalid filter off). In chunks on the pool."""
    keep = np.empty(len(code), dtype=bool)

    def part(a, b):
        np.equal(code[a:b], 0, out=keep[a:b])
        if bad is not None:
            keep[a:b] &= ~bad[a:b]
        return int(np.count_nonzero(keep[a:b]))

    return keep, sum(parallel.run(part, parallel.spans(len(code))))


@dataclass
class IngestConfig:
    """The ingest stage's top-level parameters: ``max_points`` (a larger scan fails as too large,
    checked before decoding), ``min_voxels`` (fewer voxels left: too little to register),
    ``keep_points`` (the filtered points kept in the result), ``max_coordinate_m`` (points beyond it,
    counted from the scanner, are invalid), ``max_median_range_m`` (a scan whose median point lies farther from
    the scanner is no terrestrial scan: corrupt coordinates, e.g. a field declared INT16 over float32
    bytes; the longest-range TLS reach about 6 km) and ``max_voxels`` (a reduced scan with more
    voxels fails: the budget of the later stages' work and memory) and ``min_off_plane`` (a scan with fewer
    planar voxels facing away from its dominant plane is one plane and fails: its in-plane position and heading
    cannot be registered; unless it has targets; core/surface_directions.py; 0 turns the test off)."""

    max_points: int = field(default=60_000_000, metadata={"min": 1})
    min_voxels: int = field(default=200, metadata=NON_NEGATIVE)
    keep_points: bool = False
    max_coordinate_m: float = field(default=20_000.0, metadata=POSITIVE)
    max_median_range_m: float = field(default=6_000.0, metadata=POSITIVE)
    max_voxels: int = field(default=20_000_000, metadata={"min": 1})
    min_off_plane: int = field(default=10, metadata=NON_NEGATIVE)


class ScanIngest:
    """Filters (guide 3.3) and voxel reduction (guide 5.5, Table 2) of each incoming scan."""

    def __init__(self, params: dict | None = None):
        params = params or {}
        self.filters = FilterConfig.from_dict(params.get("filters"))
        self.targets = TargetConfig.from_dict(params.get("targets"))
        self.scene = load_keys(SceneConfig, params)
        # scene_preset auto: the provisional (finest Table 2) voxel until the project's first scan decides
        # (self.voxel_choice, core/voxels/choice.py); else the named preset's or voxel_size
        self.voxel_size = self.scene.voxel
        self.voxel_choice: VoxelChoice | None = None
        self.voxel_scan: int | None = None  # the scan that decided it
        # the ICP's plane test, which the auto voxel must pass at the measured noise
        self.max_planarity = float(section_dict(params.get("icp"), "icp").get("max_planarity", 0.04))
        # what the ICP needs of a scan to register it at all (core/surface_directions.py)
        self.icp = ICPConfig.from_dict(params.get("icp"))
        self.noise = NoiseConfig.from_dict(params.get("noise"))
        cfg = load_keys(IngestConfig, params)
        self.max_points = cfg.max_points
        self.min_voxels = cfg.min_voxels
        # the filtered full-resolution points in IngestResult.scan (a copy as large as the scan):
        # off by default, nothing downstream of the ingest uses them
        self.keep_points = cfg.keep_points
        # scanner-frame coordinates beyond this are not measurements (byte order, units, georeferenced
        # files); also bounded by what the voxel keys can hold (2**20 cells each way)
        self.max_coordinate_m = min(cfg.max_coordinate_m, 0.99 * packable_extent_m(self.voxel_size))
        self.max_median_range_m = cfg.max_median_range_m
        self.max_voxels = cfg.max_voxels
        self.min_off_plane = cfg.min_off_plane

    def process(self, scan: Scan, registered_neighbours=None) -> IngestResult:
        t0 = time.perf_counter()
        if scan.status == ScanStatus.FAILED:
            return IngestResult(scan, None, time.perf_counter() - t0)
        n = len(scan)
        if n > self.max_points:
            scan.fail(
                f"scan too large: {n} points > max_points {self.max_points} "
                "(raise max_points or split the scan into chunks)"
            )
            return IngestResult(scan, None, time.perf_counter() - t0)
        bad = self._implausible(scan)
        if scan.status == ScanStatus.FAILED:
            return IngestResult(scan, None, time.perf_counter() - t0)
        pts = np.asarray(scan.points).reshape(-1, 3)
        why = self._too_spread(pts, bad)
        if why is not None:
            scan.fail(why)
            return IngestResult(scan, None, time.perf_counter() - t0)
        code, extra = filter_codes(scan, self.filters, registered_neighbours, bad=bad)
        keep, n_kept = _kept_mask(code, bad)
        out = Scan(
            index=scan.index,
            stamp_ns=scan.stamp_ns,
            points=np.zeros((0, 3)),
            frame_id=scan.frame_id,
            status=scan.status,
            reason=scan.reason,
            grid_shape=scan.grid_shape,
        )
        if self.keep_points:
            out.points = np.asarray(pts[keep], dtype=np.float64)
            out.attributes = kept_attributes(scan.attributes, keep)
        out.filter_report = filter_report(scan.filter_report, code, extra)
        target_sel = self._target_candidates(scan.attributes.get("reflectance"), code, bad)
        del code
        check_filtered(out, n, n_kept)
        if out.status == ScanStatus.FAILED:
            return IngestResult(out, None, time.perf_counter() - t0, n_kept, keep)
        spacing = point_spacing(pts, scan.grid_shape, self.noise, keep=keep)
        reduced, noise, choice, decides = self._reduce(pts, keep, spacing)
        if len(reduced) > self.max_voxels:
            out.fail(
                f"scan over budget: {len(reduced)} voxels of {reduced.voxel_size:g} m > max_voxels {self.max_voxels} "
                "(a larger voxel_size or raise max_voxels)"
            )
            return IngestResult(out, None, time.perf_counter() - t0, n_kept, keep)
        if len(reduced) < self.min_voxels:
            out.fail(
                f"too little left to register: {len(reduced)} voxels of {reduced.voxel_size:g} m "
                f"(< min_voxels {self.min_voxels}) from {n_kept} points"
            )
            return IngestResult(out, None, time.perf_counter() - t0, n_kept, keep)
        targets, rejected = (
            ([], [])
            if target_sel is None
            else extract_targets(
                np.asarray(pts[target_sel], dtype=np.float64),
                np.asarray(scan.attributes["reflectance"])[target_sel],
                self.targets,
            )
        )
        why = self._unregistrable(reduced, spacing[0]) if len(targets) < 3 else None
        if why is not None:
            out.fail(why)
            return IngestResult(out, None, time.perf_counter() - t0, n_kept, keep)
        out.noise = noise
        note = self._voxel_note(scan.index, choice, decides)
        return IngestResult(
            out, reduced, time.perf_counter() - t0, n_kept, keep, targets, rejected, noise, choice, note
        )

    def _reduce(self, pts: np.ndarray, keep: np.ndarray, spacing) -> tuple:
        """(reduced scan, its noise, the voxel this scan alone would take or None, True when it decides the
        project voxel). The noise is the scan's own, measured from its reduced voxels (what the ICP stage
        measures from /tls/scans too), with its point spacing from the kept points.

        ``scene_preset: auto``: the project's first scan is reduced at the Table 2 voxel of its extent, its
        noise measured there, and the voxel chosen (core/voxels/choice.py ``choose_voxel``) is merged
        from those voxels' moments (a power of two); every later scan is reduced at that project voxel,
        and the voxel it alone would take is computed for its status record."""
        first = self.scene.auto and self.voxel_choice is None and self.voxel_scan is None
        choice = None
        if self.scene.auto:
            step = max(1, len(pts) // 200_000)
            extent = scan_extent(np.asarray(pts[::step])[np.asarray(keep[::step])])
            preset = extent_preset(extent)
        v = PRESETS[preset] if first else self.voxel_size
        reduced = reduce(pts, v, viewpoint=np.zeros(3), keep=keep)
        noise = estimate_noise(reduced, self.noise).with_spacing(spacing)
        if self.scene.auto:
            choice = choose_voxel(
                preset,
                extent,
                sampling_of(reduced, self.max_planarity),
                noise.median_range_m,
                noise.sigma_m,
                noise_measured=not noise.fallback,
                max_planarity=self.max_planarity,
            )
        if first:
            f = int(round(choice.voxel_m / v))
            if f > 1 and len(reduced):
                # (its edge the choice's, not f x v0 in floating point: 0.15, not 0.15000000000000002)
                reduced = replace(reduced.coarsen(f), voxel_size=choice.voxel_m)
                noise = estimate_noise(reduced, self.noise).with_spacing(spacing)
        return reduced, noise, choice, first

    def _unregistrable(self, reduced: VoxelCloud, spacing_m: float) -> str | None:
        """Why the ICP could register this scan against no neighbour (core/surface_directions.py), or None:
        too few planes for an accepted registration, or one plane only."""
        why = too_few_surfaces_reason(
            reduced, self.icp.min_correspondences, self.icp.min_source_points, self.icp.max_source_planarity, spacing_m
        )
        if why is None and self.min_off_plane > 0:
            why = one_plane_reason(
                reduced,
                self.min_off_plane,
                max_planarity=self.icp.max_source_planarity,
                min_points=self.icp.min_source_points,
            )
        return why

    def adopt_voxel(self, voxel_m: float, from_index: int) -> None:
        """Take the project voxel that scan ``from_index`` decided earlier in this project (``scene_preset:
        auto``): a restarted scan_ingest node reads it from the graph's latched status records
        (nodes/rejoin.py ``GraphRecord.voxel``), so that it reduces every later scan at the voxel of the
        scans already registered instead of deciding again from the next scan. Ignored unless ``auto`` and
        still undecided here."""
        if not self.scene.auto or self.voxel_choice is not None or self.voxel_scan is not None:
            return
        self.voxel_size, self.voxel_scan = float(voxel_m), int(from_index)
        self.max_coordinate_m = min(self.max_coordinate_m, 0.99 * packable_extent_m(self.voxel_size))

    def _voxel_note(self, index: int, choice: VoxelChoice | None, decides: bool) -> str:
        """The status record's words on the voxel a scan that passed the ingest was reduced at; the first
        scan under ``scene_preset: auto`` fixes the project voxel here."""
        if choice is None:
            how = (
                f"voxel_size {self.voxel_size:g} m"
                if self.scene.voxel_size
                else f"scene_preset {self.scene.scene_preset}"
            )
            return f"voxel {self.voxel_size:.2f} m: {how} as configured"
        if decides:
            self.voxel_choice, self.voxel_scan, self.voxel_size = choice, index, choice.voxel_m
            return f"{choice.text()} (the project voxel, from this scan)"
        head = f"voxel {self.voxel_size:.2f} m: the project's, from scan_{self.voxel_scan:04d}"
        if choice.need_m > self.voxel_size * (1 + 1e-9):
            return f"{head}; this scan alone would take {choice.voxel_m:.2f} m ({choice.text()})"
        return head

    def _target_candidates(self, refl, code: np.ndarray, bad: np.ndarray | None) -> np.ndarray | None:
        """Indices of the points targets are extracted from (core/targets.py): bright enough to be a
        target, and kept by the filters - or removed only by the geometric mixed-pixel test when
        ``targets.exempt_geometry_mixed`` (default): the limb pixels of a small sphere target lie off
        their neighbours' continuation like a mixed pixel, and a 6-point sphere that loses one is lost,
        while a real blend at a target's silhouette is darker than a retro-reflector (the reflectance
        threshold removes it) and carries a high pulse deviation (the deviation filter removes it). A
        small share of the scan: no full-resolution copy is made. None without reflectance."""
        if refl is None or not self.targets.enabled:
            return None
        refl = np.asarray(refl)
        ok_codes = (0, FILTER_NAMES.index("mixed_pixels") + 1) if self.targets.exempt_geometry_mixed else (0,)

        def bright(a, b):
            with np.errstate(invalid="ignore"):
                m = refl[a:b] >= self.targets.min_reflectance_db
            c = code[a:b]
            m &= (c == ok_codes[0]) | (c == ok_codes[-1])
            if bad is not None:
                m &= ~bad[a:b]
            return np.flatnonzero(m) + a

        return np.concatenate(parallel.run(bright, parallel.spans(len(code))))

    def _too_spread(self, pts: np.ndarray, bad: np.ndarray | None) -> str | None:
        """The reason a scan is spread too far to be a terrestrial scan, or None: the median distance
        (max |coordinate|) of its finite plausible points from the scanner beyond
        ``max_median_range_m``, on a subsample of at most 200 000 points (cheap for 60 M)."""
        step = max(1, len(pts) // 200_000)
        p = np.asarray(pts[::step], dtype=np.float64)
        ok = _finite_rows(p)
        if bad is not None:
            ok &= ~bad[::step]
        if not ok.any():
            return None
        med = float(np.median(np.abs(p[ok]).max(axis=1)))
        if med <= self.max_median_range_m:
            return None
        return (
            f"implausible extent: the median point lies {med:.0f} m from the scanner "
            f"(> max_median_range_m {self.max_median_range_m:.0f} m): corrupt coordinates (field "
            "datatypes or offsets, byte order, units) or a georeferenced cloud"
        )

    def _implausible(self, scan: Scan) -> np.ndarray | None:
        """Mask of finite coordinates beyond ``max_coordinate_m``, or None: the filters treat them as
        NaN (the ``invalid`` filter removes and counts them; ``filter_report['implausible']`` says how
        many); a scan made mostly of them fails."""
        lim = np.float64(self.max_coordinate_m)  # a float64 scalar: float32 points compare exactly
        pts = np.asarray(scan.points).reshape(-1, 3)
        n = len(pts)
        if n == 0:
            return None
        bad = np.empty(n, dtype=bool)

        def test(a, b):
            # = max(|x|, |y|, |z|) > lim; np.maximum propagates NaN, and a row with a NaN is not implausible
            c = [np.abs(pts[a:b, i]) for i in range(3)]
            with np.errstate(invalid="ignore"):
                bad[a:b] = np.maximum(np.maximum(c[0], c[1]), c[2]) > lim
            return int(np.count_nonzero(bad[a:b]))

        chunks = parallel.spans(n)
        k = sum(parallel.run(test, chunks))
        if k == 0:
            return None
        scan.filter_report = {**scan.filter_report, "implausible": k}
        finite = sum(int(_finite_rows(pts[a:b]).sum()) for a, b in chunks)
        if 2 * k > finite:
            big = float(np.nanmax(np.abs(np.asarray(pts[bad], dtype=np.float64))))
            scan.fail(
                f"implausible coordinates: {k} of {n} points beyond +-{lim:.0f} m "
                f"(max |coordinate| {big:.3g} m): wrong byte order (is_bigendian), units or a "
                "georeferenced cloud (subtract an offset first)"
            )
        return bad

    @staticmethod
    def summary(result: IngestResult, n_in: int) -> str:
        rep = ", ".join(f"{k} {v}" for k, v in result.scan.filter_report.items() if v)
        vox = (
            f"{len(result.reduced)} voxels of {result.reduced.voxel_size:.2f} m"
            if result.reduced is not None
            else "no voxels"
        )
        tg = f", {len(result.targets)} targets" if result.targets else ""
        nz = f"; {result.noise.text()}" if result.noise is not None else ""
        return f"{n_in} points in, {result.kept} kept ({rep or 'nothing removed'}), {vox}{tg}{nz}"
