"""The offline command: a bag's input topics through one :class:`~tls_registration.app.session.Session`
in log-time order, in one process, deterministic (same input, same output). It writes what the graph
would publish (session.mcap), poses.json, registrations.json, report.html and timing.json.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..core.chunks import ChunkAssembler, ChunkError, ChunkFailure, parse_chunk_frame
from ..core.scan import PLACED
from ..io.bags import BagReader, BagWriter
from ..io.messages import cdr_frame_id
from ..io.params import load_params
from ..io.report import write_report
from ..io.results import write_json
from .priors import load_priors
from .records import Output
from .session import Session

INPUT_TOPICS = {
    "/scanner/points": "points",
    "/scanner/imu": "imu",
    "/scanner/mag": "mag",
    "/scanner/gnss": "gnss",
    "/scanner/pressure": "pressure",
    "/tls/manual_prealignment": "manual",
}


def _points(session: Session, assembler: ChunkAssembler, msg, log_time_ns: int) -> list[Output]:
    """One /scanner/points message: a whole scan, or a chunk (frame '<frame>#chunk=i/n') that completes
    one. A scan gets its id when it is complete (or has failed), as in the scan_ingest node."""
    try:
        chunk = parse_chunk_frame(msg.header.frame_id)
    except ChunkError as e:
        return session.fail(session.new_index(), 0, f"malformed chunk frame id: {e}", "scan_ingest")
    if chunk is not None:
        r = assembler.add(msg, log_time_ns)
        outs = [
            o
            for f in assembler.take_evicted()
            for o in session.fail(session.new_index(), f.stamp_ns, f.reason, "scan_ingest")
        ]
        if r is None:
            return outs
        if isinstance(r, ChunkFailure):
            return outs + session.fail(session.new_index(), r.stamp_ns, r.reason, "scan_ingest")
        return outs + session.on_cloud(session.new_index(), r.msg, stamp_ns=r.stamp_ns, frame_id=r.frame)
    return session.on_cloud(session.new_index(), msg)


def _progress_bar(bag) -> tqdm:
    """A progress bar over the bag's scans (a chunked scan counts once)."""
    frames = [cdr_frame_id(m.data) for m in BagReader(bag, ["/scanner/points"])]
    n_scans = sum(1 for f in frames if "#chunk=" not in f or "#chunk=0/" in f)
    return tqdm(total=n_scans, unit="scan", desc="registering")


def _run(session: Session, reader: BagReader, w: BagWriter, bar: tqdm | None) -> None:
    """Every input message of the bag into the session, every output into ``w`` at the log time of the
    message it came from; at the end the scans whose chunks never completed fail, and the session ends
    with the full network (the updates between the full snapshots carry only what changed)."""
    assembler = ChunkAssembler(max_points=session.ingest.max_points)
    m = None
    for m in reader:
        kind = INPUT_TOPICS.get(m.topic)
        # a chunked scan whose chunks stopped coming fails (and gets its id) before anything newer
        for f in assembler.expire(m.log_time_ns):
            for o in session.fail(session.new_index(), f.stamp_ns, f.reason, "scan_ingest"):
                w.write_msg(o.topic, o.msgtype, o.msg, m.log_time_ns)
        if kind == "points":
            outs = []
            try:
                msg = m.decode()
            except Exception as e:
                outs = session.fail(
                    session.new_index(),
                    0,
                    f"malformed PointCloud2: cannot decode: {type(e).__name__}: {e}",
                    "scan_ingest",
                )
            else:
                outs = _points(session, assembler, msg, m.log_time_ns)
            for o in outs:
                w.write_msg(o.topic, o.msgtype, o.msg, m.log_time_ns)
            if bar is not None:
                bar.n = session.next_index
                bar.refresh()
        elif kind == "manual":
            try:
                session.on_manual(m.decode())
            except ValueError:  # not a scan id: ignored, as the node does (it logs a warning)
                pass
        elif kind is not None:
            try:
                session.on_sensor(kind, m.decode())
            except Exception:  # a corrupt sensor message is skipped (the filter notes gaps)
                pass
    last_ns = None
    for f in assembler.flush("the bag ended before the last chunk"):
        for o in session.fail(session.new_index(), f.stamp_ns, f.reason, "scan_ingest"):
            w.write_msg(o.topic, o.msgtype, o.msg, f.stamp_ns)
        last_ns = f.stamp_ns
    if last_ns is None:
        last_ns = m.log_time_ns if m is not None else 0  # the last message of the bag
    for o in session.final_outputs():
        w.write_msg(o.topic, o.msgtype, o.msg, last_ns)


def _summary(session: Session, bag, out: Path, poses: dict, seconds: float, bag_error) -> dict:
    """What `tls-registration process` prints (and timing.json holds): scans, registered, failed, run
    time, per-scan latency, the bag's read error and the control-point check."""
    tim = [t.total_s for t in session.timings]
    summary = {
        "bag": str(bag),
        "out": str(out),
        "scans": len(poses["scans"]),
        "registered": sum(1 for s in poses["scans"] if s["status"] in PLACED),
        "failed": sum(1 for s in poses["scans"] if s["status"] == "failed"),
        "seconds": seconds,
        "latency_median_s": float(np.median(tim)) if tim else None,
        "latency_max_s": float(np.max(tim)) if tim else None,
        "bag_error": bag_error,
    }
    cp = session.control_report
    if cp is not None:
        tab = cp["table"]["rows"]
        summary["control_points"] = {
            "n": cp["table"]["n"],
            "role": cp["role"],
            "mean_dist_m": tab.get("mean", {}).get("dist"),
            "max_dist_m": tab.get("maximum", {}).get("dist"),
            "redundancy": (cp.get("fit") or {}).get("redundancy"),
            "reason": cp.get("reason", ""),
        }
    return summary


def process_bag(
    bag, out_dir, params_file=None, priors_file=None, progress: bool = True, control_points_file=None
) -> dict:
    """The offline command: the same core in one process, deterministic (same input, same output).
    ``control_points_file`` (CSV name,x,y,z[,sigma]) overrides the parameter ``control_points.file``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    params = load_params(params_file)
    if control_points_file:
        params["control_points"] = {**(params.get("control_points") or {}), "file": str(control_points_file)}
    session = Session(params, load_priors(priors_file))
    reader = BagReader(bag, INPUT_TOPICS)
    bar = _progress_bar(bag) if progress else None
    t_start = time.perf_counter()
    with BagWriter(out / "session.mcap") as w:
        _run(session, reader, w, bar)
    if bar is not None:
        bar.close()
    poses = session.poses_json()
    write_json(out / "poses.json", poses)
    write_json(out / "registrations.json", session.registrations_json())
    write_report(out / "report.html", session)
    summary = _summary(session, bag, out, poses, time.perf_counter() - t_start, reader.error)
    write_json(
        out / "timing.json",
        {"scans": [t.__dict__ | {"total_s": t.total_s} for t in session.timings], "summary": summary},
    )
    return summary
