"""Batch reprocessing of a finished project: its pairwise registrations as tasks on Dask distributed, the
block adjustment central.

A result folder of ``process`` (or of ``run`` with ``output_dir``) holds the adjusted poses (poses.json),
the pairs tried (registrations.json) and what the stages published (session.mcap: each scan's prior, its
prealignment record, the datum). Reprocessing re-runs every pairwise registration of the candidate pairs
from the previous adjusted poses and adjusts the network once, in four steps:

1. the candidate pairs (:func:`candidate_pairs`): those of registrations.json (``pairs="registrations"``)
   or recomputed from the previous poses (``"overlap"``: the reduced scans placed at their poses share at
   least ``network.min_shared_fraction`` of their coarse overlap voxels, the best ``max_attempts``
   earlier scans of each scan, as the registration stage ranks them);
2. the tasks: each scan needed is read once from the bag by the client and sent once to a worker
   (``scatter``), which ingests it (app/ingest.py, the same filters and voxel reduction as ``process``);
   each reference scan's ICP target model is built once (core/icp ReferenceModel); each pair is the
   registration stage's ICP from a given start with its searches (core/registration
   ``RegistrationStage.register_given``). Dask moves a model or a reduced scan to another worker only
   where a pair needs it there. Without a cluster (``workers=0``) the very same functions run in this
   process, one after the other: the single-process reference;
3. the results sorted by pair (a, b) and entered into the network in that order with the priors and the
   datum of session.mcap (the same path the block_adjuster node takes from its topics), one block
   adjustment (core/network: data snooping, partial redundancy, stationing accuracy, global test);
4. poses.json, registrations.json, report.html and reprocess.json (the tasks' times, the serial parts)
   in the output folder.

Deterministic: every task is a pure function of its inputs (fixed ICP seed, chunked threads whose
results do not depend on scheduling: core/parallel.py), and the adjustment sees the pairs in sorted order,
so poses.json and registrations.json are byte-identical for any number of workers on the same machine
(different CPUs or BLAS builds may differ in the last bits).

The start of a pair is the previous adjusted relative pose inv(T_a) T_b with a stated covariance
(``start_sigma_m``, ``start_sigma_deg``, 1 sigma per axis, in a's axes): wide against the ICP's own
precision so that it gates (the prior's test rejects a pair far from the previous network) and sets the
coarse reach, but carries little weight where the scans determine the pose.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core import overlap
from ..core.chunks import ChunkAssembler, ChunkFailure, parse_chunk_frame
from ..core.icp import ReferenceModel
from ..core.noise import ScanNoise
from ..core.registration import RegistrationStage
from ..core.registration.config import NetworkConfig
from ..core.registration.records import PairwiseRegistration, pair_record, pairs_text
from ..core.scan import PLACED, scan_index
from ..core.settings import Settings
from ..core.transforms import inv
from ..core.voxels import VoxelCloud
from ..io import messages as M
from ..io.bags import BagReader
from ..io.params import load_params
from ..io.report import write_report
from ..io.results import read_poses, write_json
from .ingest import CloudIngest
from .priors import prior_from_values
from .records import read_prior
from .session import Session

PAIR_SOURCES = ("registrations", "overlap")


class ReprocessError(ValueError):
    """A result folder or bag that cannot be reprocessed (one line: the file and what is missing)."""


# ------------------------------------------------------------------ the project
@dataclass
class Project:
    """A finished project as reprocessing reads it: the previous poses, the pairs tried, the priors."""

    result_dir: Path
    bag: Path
    scans: list[dict]  # poses.json scans (T_project_scan, covariance as arrays)
    pairs_tried: list[tuple[int, int]]  # registrations.json, in its order
    priors: dict[int, tuple[int, np.ndarray, np.ndarray]] = field(default_factory=dict)  # index: (stamp, T, C)
    prior_values: dict[int, dict] = field(default_factory=dict)  # index: the prealignment's record values
    datum: int | None = None
    voxel_m: float | None = None  # the project's reduction voxel (poses.json ``voxel``; None: an older result)

    @property
    def poses(self) -> dict[int, np.ndarray]:
        return {
            int(s["index"]): s["T_project_scan"]
            for s in self.scans
            if s["T_project_scan"] is not None and s["status"] in PLACED
        }


def load_project(result_dir, bag=None) -> Project:
    """The result folder ``result_dir`` (poses.json, registrations.json; session.mcap for the priors) and
    its input bag (``bag``, else the one timing.json names)."""
    d = Path(result_dir)
    if not (d / "poses.json").is_file():
        raise ReprocessError(f"{d}: no poses.json (a result folder of `tls-registration process` is needed)")
    poses = read_poses(d / "poses.json")
    pairs = []
    if (d / "registrations.json").is_file():
        regs = json.loads((d / "registrations.json").read_text())["registrations"]
        pairs = [(scan_index(r["a"]), scan_index(r["b"])) for r in regs]
    if bag is None:
        t = d / "timing.json"
        bag = json.loads(t.read_text())["summary"]["bag"] if t.is_file() else None
        if bag is None:
            raise ReprocessError(f"{d}: no timing.json naming the input bag: give the bag with --bag")
    bag = Path(bag)
    if not bag.exists():
        raise ReprocessError(f"{bag}: the input bag of {d} is not there (give it with --bag)")
    p = Project(d, bag, poses["scans"], pairs, voxel_m=(poses.get("voxel") or {}).get("voxel_m"))
    if (d / "session.mcap").is_file():
        _read_session(p, d / "session.mcap")
    if p.datum is None:  # no session record: the first scan placed
        p.datum = min(p.poses, default=None)
    return p


def _read_session(p: Project, path: Path) -> None:
    """The priors (/tls/prealignment), the prealignment's record of each prior and the datum
    (/tls/network/status) that the stages published in the previous run."""
    for m in BagReader(path, ["/tls/prealignment", "/tls/network/status"]):
        msg = m.decode()
        if m.topic == "/tls/prealignment":
            index, stamp, T, C = read_prior(msg)
            p.priors[index] = (stamp, T, C)
            continue
        for rec in M.read_diagnostics(msg):
            v = rec["values"]
            if rec["hardware_id"] == "prealignment" and "project_frame" in v:
                p.prior_values[scan_index(rec["name"])] = dict(v)
            elif rec["hardware_id"] == "icp_registration" and v.get("role") == "datum":
                p.datum = scan_index(rec["name"])


def candidate_pairs(project: Project, source: str, keys: dict[int, np.ndarray] | None, net: NetworkConfig) -> list:
    """The pairs (a, b) to register, sorted, each once, both ends placed before: from registrations.json,
    or by overlap of the scans' coarse voxel keys at their previous poses (``keys``: scan -> sorted keys)."""
    placed = project.poses
    if source == "registrations":
        pairs = {(a, b) for a, b in project.pairs_tried if a in placed and b in placed and a != b}
        return sorted(pairs)
    if source != "overlap":
        raise ReprocessError(f"pairs: {source!r} is not one of {', '.join(PAIR_SOURCES)}")
    pairs = set()
    order = sorted(keys)
    for k, b in enumerate(order):
        if k == 0:
            continue
        ranked = overlap.candidate_neighbours(keys[b], {a: keys[a] for a in order[:k]}, k=k)
        chosen = [a for a, _, frac in ranked if frac >= net.min_shared_fraction][: net.max_attempts]
        pairs.update((a, b) for a in chosen)
    return sorted(pairs)


# ------------------------------------------------------------------ the tasks (pure functions)
@dataclass
class ReducedScan:
    """A scan as the tasks pass it: its reduced voxels and noise (None with the reason when its ingest
    failed), the seconds its ingest took."""

    index: int
    voxels: VoxelCloud | None
    noise: ScanNoise | None
    reason: str = ""
    cpu_s: float = 0.0


@dataclass
class Reference:
    """A reference scan's ICP target model and noise."""

    index: int
    model: ReferenceModel | None
    noise: ScanNoise | None
    cpu_s: float = 0.0


@dataclass
class PairTask:
    """A pair's result and its CPU time."""

    pair: PairwiseRegistration | None
    a: int
    b: int
    reason: str = ""
    cpu_s: float = 0.0


@dataclass
class ScanSummary:
    """What the client keeps of a reduced scan: noise, centroids (for the report), overlap keys."""

    index: int
    noise: ScanNoise | None
    centroids: np.ndarray | None
    keys: np.ndarray | None
    reason: str = ""


_STAGES: dict[str, RegistrationStage] = {}


def _stage(params: dict) -> RegistrationStage:
    """One registration stage per process and params (it holds only the configuration and the noises)."""
    key = json.dumps(params, sort_keys=True, default=str)
    if key not in _STAGES:
        _STAGES.clear()
        _STAGES[key] = RegistrationStage(params, Settings.from_params(params).voxel_size)
    return _STAGES[key]


def ingest_scan(params: dict, index: int, msg, stamp_ns: int, frame_id: str) -> ReducedScan:
    """A PointCloud2 of the bag -> the reduced scan (the ingest stage of ``process``)."""
    c0 = time.process_time()
    res, _ = CloudIngest(params).process_cloud(index, msg, stamp_ns=stamp_ns, frame_id=frame_id)
    if not res.ok:
        return ReducedScan(index, None, None, res.scan.reason, time.process_time() - c0)
    return ReducedScan(index, res.reduced, res.noise, "", time.process_time() - c0)


def summarise(params: dict, scan: ReducedScan, T: np.ndarray | None) -> ScanSummary:
    """The small part of a reduced scan the client needs; overlap keys at the previous pose ``T``."""
    if scan.voxels is None:
        return ScanSummary(scan.index, None, None, None, scan.reason)
    cell = NetworkConfig.from_dict(params.get("network")).at_voxel(_stage(params).config.voxel_size).overlap_voxel_m
    keys = None if T is None else overlap.scan_keys(scan.voxels.centroids, T, cell, presample=0)
    return ScanSummary(scan.index, scan.noise, scan.voxels.centroids, keys)


def build_reference(params: dict, scan: ReducedScan) -> Reference:
    """The ICP target model of a reference scan (built once, used by every pair it is the reference of)."""
    c0 = time.process_time()
    if scan.voxels is None:
        return Reference(scan.index, None, None)
    model = ReferenceModel.from_voxels(scan.voxels, config=_stage(params).config)
    return Reference(scan.index, model, scan.noise, time.process_time() - c0)


def register_pair(
    params: dict, ref: Reference, src: ReducedScan, T_a: np.ndarray, T_b: np.ndarray, start_cov: np.ndarray
) -> PairTask:
    """The registration stage's ICP of scan b (``src``) against reference a from the start inv(T_a) T_b."""
    c0 = time.process_time()
    a, b = ref.index, src.index
    if ref.model is None or src.voxels is None:
        why = src.reason if src.voxels is None else f"reference scan_{a:04d} not ingested"
        return PairTask(None, a, b, why or "not ingested")
    stage = _stage(params)
    stage.noise[a], stage.noise[b] = ref.noise, src.noise
    try:
        pair = stage.register_given(a, b, src.voxels, ref.model, T_a, inv(T_a) @ T_b, start_cov, start="reprocess")
    finally:
        stage.noise.pop(a, None), stage.noise.pop(b, None)
    return PairTask(pair, a, b, "", time.process_time() - c0)


def start_covariance(sigma_m: float, sigma_deg: float) -> np.ndarray:
    """The 6x6 start covariance of every pair (x y z rx ry rz; m, rad)."""
    return np.diag([sigma_m**2] * 3 + [np.radians(sigma_deg) ** 2] * 3)


# ------------------------------------------------------------------ reading the bag once
def scan_messages(bag: Path, stamps: dict[int, int], wanted: set[int]) -> Iterator[tuple[int, object, int, str]]:
    """(index, PointCloud2, stamp_ns, frame_id) of the wanted scans, read once from the bag in log-time
    order; a scan is found by its stamp in poses.json (chunked scans reassembled as ``process`` does)."""
    by_stamp = {s: i for i, s in stamps.items() if i in wanted}
    assembler = ChunkAssembler()
    for m in BagReader(bag, ["/scanner/points"]):
        try:
            msg = m.decode()
            frame = str(msg.header.frame_id)
            stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        except Exception:
            continue  # a scan that failed in the previous run already: it is not wanted
        if parse_chunk_frame(frame) is not None:
            r = assembler.add(msg, m.log_time_ns)
            if r is None or isinstance(r, ChunkFailure):
                continue
            msg, stamp, frame = r.msg, r.stamp_ns, r.frame
        if stamp in by_stamp:
            yield by_stamp.pop(stamp), msg, stamp, frame


# ------------------------------------------------------------------ the engines
class LocalEngine:
    """The tasks in this process, one after the other (the single-process reference)."""

    workers = 0
    startup_s = 0.0

    def put(self, fn: Callable, *args):
        return fn(*args)

    def scatter(self, x):
        return x

    def results(self, items: list):
        return list(items)

    def close(self):
        pass


def _warm_up() -> bool:
    from . import reprocess  # noqa: F401  (the worker's first import of the package and its core)

    return True


class DaskEngine:
    """The tasks on Dask distributed: a LocalCluster of ``workers`` processes (one thread each), or the
    running scheduler at ``scheduler`` (tcp://host:8786)."""

    def __init__(self, workers: int = 2, scheduler: str | None = None):
        from dask.distributed import Client, LocalCluster

        if scheduler:
            self.cluster = None
            self.client = Client(scheduler, timeout="30s")
        else:
            # a worker process is one ICP at a time (core/parallel.py uses two threads inside it); no
            # dashboard (its port may be taken), no spilling to the working directory
            self.cluster = LocalCluster(
                n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0", memory_limit=0
            )
            self.client = Client(self.cluster)
        self.workers = len(self.client.scheduler_info()["workers"])
        # every worker imports the package once before the first task (a cold import is seconds): the
        # start-up is timed apart from the tasks
        t0 = time.perf_counter()
        self.client.run(_warm_up)
        self.startup_s = time.perf_counter() - t0

    def put(self, fn: Callable, *args):
        return self.client.submit(fn, *args, pure=False)

    def scatter(self, x):
        return self.client.scatter(x)

    def results(self, futures: list):
        return self.client.gather(futures)

    def close(self):
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def engine_for(workers: int, scheduler: str | None):
    if scheduler:
        return DaskEngine(scheduler=scheduler)
    if workers <= 0:
        return LocalEngine()
    return DaskEngine(workers=workers)


# ------------------------------------------------------------------ the run
@dataclass
class ReprocessResult:
    """What the command prints and reprocess.json holds."""

    summary: dict
    tasks: dict


def _run_tasks(project: Project, params: dict, engine, source: str, start_cov: np.ndarray, progress) -> tuple:
    """Steps 1 and 2: scans, references and pairs as tasks. Returns (summaries, pair tasks, serial times)."""
    poses = project.poses
    stamps = {int(s["index"]): int(s["stamp_ns"]) for s in project.scans}
    net = NetworkConfig.from_dict(params.get("network")).at_voxel(Settings.from_params(params).voxel_size)
    wanted = set(poses)
    if source == "registrations":
        pairs = candidate_pairs(project, source, None, net)
        wanted = {i for p in pairs for i in p}
    t0 = time.perf_counter()
    reduced = {}
    for index, msg, stamp, frame in scan_messages(project.bag, stamps, wanted):
        reduced[index] = engine.put(ingest_scan, params, index, engine.scatter(msg), stamp, frame)
    t_read = time.perf_counter() - t0
    order = sorted(reduced)
    summaries = dict(
        zip(order, engine.results([engine.put(summarise, params, reduced[i], poses.get(i)) for i in order]))
    )
    if source == "overlap":
        keys = {i: s.keys for i, s in summaries.items() if s.keys is not None}
        pairs = candidate_pairs(project, source, keys, net)
    pairs = [(a, b) for a, b in pairs if a in reduced and b in reduced]
    refs = {a: engine.put(build_reference, params, reduced[a]) for a in sorted({a for a, _ in pairs})}
    futures = [engine.put(register_pair, params, refs[a], reduced[b], poses[a], poses[b], start_cov) for a, b in pairs]
    done = engine.results(futures)
    if progress is not None:
        progress(len(done))
    ingest_cpu = engine.results([engine.put(_cpu_of, reduced[i]) for i in order])
    ref_cpu = engine.results([engine.put(_cpu_of, refs[a]) for a in sorted(refs)])
    times = {"read_and_send_s": t_read, "ingest_cpu_s": ingest_cpu, "reference_cpu_s": ref_cpu}
    times["missing"] = wanted - set(reduced)
    return summaries, sorted(done, key=lambda t: (t.a, t.b)), times


def _cpu_of(x) -> float:
    return float(x.cpu_s)


def adjust(project: Project, params: dict, summaries: dict, tasks: list[PairTask], missing: set) -> Session:
    """Step 3: the network from the priors, the datum and the pair results (in sorted order), adjusted
    once. Returns the session whose network, noises and centroids the result files are written from."""
    session = Session(params)
    net = session.network
    prev = project.poses
    for s in sorted(project.scans, key=lambda s: s["index"]):
        i = int(s["index"])
        st, T, C = project.priors.get(i, (int(s["stamp_ns"]), s["T_project_scan"], None))
        if T is None:
            net.fail_scan(i, int(s["stamp_ns"]), s["reason"] or "failed in the previous run")
            continue
        net.add_scan(i, int(s["stamp_ns"]), T, C)
        summ = summaries.get(i)
        if summ is not None and summ.noise is not None:
            session.registration.noise[i] = summ.noise
            session.centroids[i] = summ.centroids
        elif summ is not None:
            net.fail_scan(i, int(s["stamp_ns"]), f"ingest failed in the reprocessing: {summ.reason}")
    d = project.datum
    if d is None or d not in project.priors:
        raise ReprocessError(f"{project.result_dir}: no datum scan with a prior in session.mcap")
    _, Td, Cd = project.priors[d]
    session.add_datum(d, Td, prior_from_values(Td, Cd, project.prior_values.get(d)))
    accepted: dict[int, list] = {}
    tried: dict[int, list] = {}
    for t in tasks:
        if t.pair is None:
            continue
        p = t.pair
        rec = pair_record(p, int(net.scans[p.b].stamp_ns))
        tried.setdefault(p.b, []).append(p)
        if p.result.accepted:
            for x in (p.a, p.b):
                if x not in net.ba.poses:
                    net.ba.add_scan(x, prev[x])
            accepted.setdefault(p.a, []).append(p)
            accepted.setdefault(p.b, []).append(p)
        net.add_registration(p.a, p.b, p.result.T, p.result.covariance, rec)
    for i in sorted(net.scans):
        s = net.scans[i]
        if s.stage_failed or i not in project.priors:
            continue
        _, T, C = project.priors[i]
        prior = prior_from_values(T, C, project.prior_values.get(i))
        if i != d:
            net.add_inclination(i, T, C, measured=prior.roll_pitch_measured)
            net.add_gnss(i, prior.gnss_enu, prior.gnss_cov)
            if i not in accepted:
                why = pairs_text(tried.get(i, [])) or "no candidate pair"
                net.unregistered(i, s.stamp_ns, f"no registration accepted in the reprocessing: {why}")
        if i in missing:
            net.unregistered(i, s.stamp_ns, "not found in the bag by its stamp: not reprocessed")
    session.state = net.adjust(full=True)
    return session


def reprocess(
    result_dir,
    out_dir,
    bag=None,
    params_file=None,
    workers: int = 0,
    scheduler: str | None = None,
    pairs: str = "registrations",
    start_sigma_m: float = 0.05,
    start_sigma_deg: float = 0.5,
    progress=None,
) -> ReprocessResult:
    """Reprocess the project of ``result_dir`` into ``out_dir`` (see the module docstring)."""
    if pairs not in PAIR_SOURCES:
        raise ReprocessError(f"--pairs {pairs!r}: one of {', '.join(PAIR_SOURCES)}")
    if not (start_sigma_m > 0 and start_sigma_deg > 0):
        raise ReprocessError("the start sigmas must be > 0")
    params = load_params(params_file)
    settings = Settings.from_params(params)  # every key checked before anything runs
    project = load_project(result_dir, bag)
    if settings.scene.auto:
        # scene_preset auto: every task at the project's voxel, the one the first scan decided (poses.json);
        # each worker's ingest would otherwise decide again from the first scan it is given
        params = {**params, "voxel_size": project.voxel_m or settings.voxel_size}
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    engine = engine_for(workers, scheduler)
    t_start = time.perf_counter() - t0
    try:
        summaries, tasks, times = _run_tasks(
            project, params, engine, pairs, start_covariance(start_sigma_m, start_sigma_deg), progress
        )
        n_workers = engine.workers
    finally:
        engine.close()
    t_tasks = time.perf_counter() - t0
    t1 = time.perf_counter()
    session = adjust(project, params, summaries, tasks, times.pop("missing"))
    t_adjust = time.perf_counter() - t1
    poses = session.poses_json()
    poses["reprocessed"] = {
        "from": str(project.result_dir),
        "bag": str(project.bag),
        "pairs": pairs,
        "n_pairs": len(tasks),
        "start_sigma_m": start_sigma_m,
        "start_sigma_deg": start_sigma_deg,
        "method": "every candidate pair re-registered from the previous adjusted poses, one block adjustment",
    }
    write_json(out / "poses.json", poses)
    write_json(out / "registrations.json", session.registrations_json())
    write_report(out / "report.html", session)
    placed = sum(1 for s in poses["scans"] if s["status"] in PLACED)
    summary = {
        "from": str(project.result_dir),
        "out": str(out),
        "workers": n_workers,
        "scheduler": scheduler,
        "scans": len(poses["scans"]),
        "registered": placed,
        "pairs": len(tasks),
        "accepted": sum(1 for t in tasks if t.pair is not None and t.pair.result.accepted),
        "seconds": time.perf_counter() - t0,
        "startup_s": t_start,
        "tasks_s": t_tasks - t_start,
        "adjust_s": t_adjust,
    }
    task_times = times | {"pair_cpu_s": {f"{t.a}-{t.b}": t.cpu_s for t in tasks}}
    write_json(out / "reprocess.json", {"summary": summary, "tasks": task_times})
    return ReprocessResult(summary, task_times)


__all__ = [
    "PAIR_SOURCES",
    "ReprocessError",
    "candidate_pairs",
    "load_project",
    "reprocess",
]
