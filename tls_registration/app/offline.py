"""The offline command: a bag's input topics through one :class:`~tls_registration.app.session.Session`
in log-time order, in one process, deterministic (same input, same output). It writes what the graph
would publish (session.mcap), poses.json, registrations.json, report.html and timing.json.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from .. import heap
from ..core.chunks import ChunkAssembler, ChunkError, ChunkFailure, parse_chunk_frame
from ..core.scan import PLACED, status_record
from ..core.stamps import StampCheck
from ..io import messages as M
from ..io.bags import BagError, BagReader, BagWriter
from ..io.messages import cdr_frame_id
from ..io.params import load_params
from ..io.report import write_report
from ..io.results import write_json
from .priors import load_priors, unused_priors
from .records import Output, status_output
from .session import Session

INPUT_TOPICS = {
    "/scanner/points": "points",
    "/scanner/imu": "imu",
    "/scanner/mag": "mag",
    "/scanner/gnss": "gnss",
    "/scanner/pressure": "pressure",
    "/tls/manual_prealignment": "manual",
}


class WaitingScans:
    """The ingested scans whose prior the sensor data do not determine yet (app/sensor_feed.py
    ``SensorFeed.ready``: the IMU has not shown the motion after the scan), in arrival order, as the graph
    holds them: a scan is ingested and has its id when it comes in (the scan_ingest node), and goes on
    to the prior, the ICP and the adjustment (the prealignment node) once the data determine its prior,
    once a later scan has been ingested, or at the end of the bag. A scan that fails its ingest ends at
    once and is no later scan for the others (the prealignment node never sees it)."""

    def __init__(self, session: Session):
        self.session = session
        self.scans: list[tuple[object, int]] = []  # (IngestResult, points in)

    def add(self, msg, stamp_ns: int, frame_id: str) -> list[Output]:
        """A complete scan in: ingested now; if that fails, its failure, else those before it go on (a
        later scan came in), then it if its prior is determined."""
        index = self.session.new_index()
        try:
            res, n_in = self.session.ingest_cloud(index, msg, stamp_ns=stamp_ns, frame_id=frame_id)
        except Exception as e:
            return _ingest_error(self.session, index, stamp_ns, e)
        if not res.ok:
            try:
                return self.session.register_ingested(res, n_in)  # its ingest records and its failure
            except Exception as e:
                return _ingest_error(self.session, index, stamp_ns, e)
        outs = self.release(force=True)
        self.scans.append((res, n_in))
        self.session.sensors.note_scan(res.scan.stamp_ns)
        return outs + self.release()

    def release(self, force: bool = False) -> list[Output]:
        """The waiting scans whose prior is determined (all of them with ``force``), through the session."""
        outs: list[Output] = []
        while self.scans and (force or self.session.sensors.ready(self.scans[0][0].scan.stamp_ns)):
            res, n_in = self.scans.pop(0)
            try:
                outs += self.session.register_ingested(res, n_in)
            except Exception as e:  # never the run (as before on_cloud was split)
                outs += _ingest_error(self.session, res.scan.index, res.scan.stamp_ns, e)
        return outs


def _points(
    session: Session,
    assembler: ChunkAssembler,
    msg,
    log_time_ns: int,
    stamps: StampCheck | None = None,
    waiting: WaitingScans | None = None,
) -> list[Output]:
    """One /scanner/points message: a whole scan, or a chunk (frame '<frame>#chunk=i/n') that completes
    one. A scan gets its id when it is complete (or has failed), as in the scan_ingest node; a complete
    scan goes on when its prior is determined (``waiting``; None: at once). A message
    without a usable header fails as a scan of its own (never an exception), and so does one whose
    stamp is an outlier against the sensor clock (core/stamps.py)."""
    try:
        frame_id = str(msg.header.frame_id)
        stamp_ns = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
    except (AttributeError, TypeError, ValueError) as e:
        return session.fail(session.new_index(), 0, f"malformed PointCloud2: no usable header ({e})", "scan_ingest")
    why = stamps.check_scan(stamp_ns, log_time_ns) if stamps is not None else None
    if why is not None:
        return session.fail(session.new_index(), log_time_ns, why, "scan_ingest")
    try:
        chunk = parse_chunk_frame(frame_id)
    except ChunkError as e:
        return session.fail(session.new_index(), stamp_ns, f"malformed chunk frame id: {e}", "scan_ingest")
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
        return outs + _complete(session, r.msg, r.stamp_ns, r.frame, waiting)
    return _complete(session, msg, stamp_ns, frame_id, waiting)


def _complete(session: Session, msg, stamp_ns: int, frame_id: str, waiting: WaitingScans | None) -> list[Output]:
    """A whole scan into the session (``waiting``: held until its prior is determined; None: at once); an
    unforeseen error in its ingest fails this scan with the error (one line), never the run."""
    if waiting is not None:
        return waiting.add(msg, stamp_ns, frame_id)
    index = session.new_index()
    session.sensors.note_scan(stamp_ns)
    try:
        return session.on_cloud(index, msg, stamp_ns=stamp_ns, frame_id=frame_id)
    except Exception as e:
        return _ingest_error(session, index, stamp_ns, e)


def _ingest_error(session: Session, index: int, stamp_ns: int, e: Exception) -> list[Output]:
    return session.fail(index, stamp_ns, f"malformed PointCloud2: cannot ingest: {_one_line(e)}", "scan_ingest")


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
    stamps = StampCheck()
    waiting = WaitingScans(session)
    m = None
    n_points = 0
    reported = 0  # the version of the rejected-sample counts last put on /tls/network/status
    for m in reader:
        kind = INPUT_TOPICS.get(m.topic)
        # a chunked scan whose chunks stopped coming fails (and gets its id) before anything newer
        for f in assembler.expire(m.log_time_ns):
            for o in session.fail(session.new_index(), f.stamp_ns, f.reason, "scan_ingest"):
                w.write_msg(o.topic, o.msgtype, o.msg, m.log_time_ns)
        if kind == "points":
            n_points += 1
            outs = []
            try:
                if m.msgtype != M.POINTCLOUD2:
                    raise TypeError(f"a {m.msgtype or 'schema-less'} message, not a sensor_msgs/msg/PointCloud2")
                msg = m.decode()
            except Exception as e:
                outs = session.fail(
                    session.new_index(),
                    m.log_time_ns,
                    f"malformed PointCloud2: cannot decode ({m.msgtype or 'no schema'}): {type(e).__name__}: {e}",
                    "scan_ingest",
                )
            else:
                outs = _points(session, assembler, msg, m.log_time_ns, stamps, waiting)
            for o in outs:
                w.write_msg(o.topic, o.msgtype, o.msg, m.log_time_ns)
            heap.release()  # between scans: the scan's freed temporaries back to the system (tls_registration/heap.py)
            if session.sensors.checks.version != reported:  # samples rejected since the last scan
                reported = session.sensors.checks.version
                o = _input_status(session.sensors.checks.lines(), m.log_time_ns)
                w.write_msg(o.topic, o.msgtype, o.msg, m.log_time_ns)
            if bar is not None:
                bar.n = session.next_index
                bar.refresh()
        elif kind == "manual":
            try:
                outs = session.on_manual(m.decode())  # a scan whose prior was made: registered again
            except Exception as e:  # not a scan id, a bad pose: rejected and counted (the node logs a warning)
                session.sensors.checks.reject(m.topic, m.log_time_ns, _one_line(e))
            else:
                for o in outs:
                    w.write_msg(o.topic, o.msgtype, o.msg, m.log_time_ns)
        elif kind is not None:
            try:
                msg = m.decode()
                stamps.add_sample(
                    int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec), m.log_time_ns
                )
                session.on_sensor(kind, msg)
            except Exception as e:  # a corrupt sensor message is rejected and counted (the filter notes gaps)
                session.sensors.checks.reject(m.topic, m.log_time_ns, f"cannot decode: {_one_line(e)}")
            for o in waiting.release():
                w.write_msg(o.topic, o.msgtype, o.msg, m.log_time_ns)
    if n_points == 0:
        raise BagError(
            f"{reader.path}: no scans: no message on /scanner/points"
            + (f" ({reader.error})" if reader.error else "")
            + (f"; the bag holds {m.topic} and others" if m is not None else "; no input message at all")
        )
    for o in waiting.release(force=True):  # the end of the data: the newest samples end the last windows
        w.write_msg(o.topic, o.msgtype, o.msg, m.log_time_ns)
    last_ns = None
    for f in assembler.flush("the bag ended before the last chunk"):
        for o in session.fail(session.new_index(), f.stamp_ns, f.reason, "scan_ingest"):
            w.write_msg(o.topic, o.msgtype, o.msg, f.stamp_ns)
        last_ns = f.stamp_ns
    if last_ns is None:
        last_ns = m.log_time_ns if m is not None else 0  # the last message of the bag
    for o in session.final_outputs():
        w.write_msg(o.topic, o.msgtype, o.msg, last_ns)
    lines = input_warnings(session, reader)
    if lines:
        o = _input_status(lines, last_ns)
        w.write_msg(o.topic, o.msgtype, o.msg, last_ns)


def _input_status(lines: list[str], stamp_ns: int) -> Output:
    """The ``input`` record on /tls/network/status: what was wrong with the input beyond the scans."""
    rec = status_record("input", "flagged", "; ".join(lines), "scan_ingest", stamp_ns, {"warnings": len(lines)})
    return status_output(stamp_ns, [rec])


def _one_line(e: Exception) -> str:
    return f"{type(e).__name__}: {e}".splitlines()[0][:300]


def input_warnings(session: Session, reader: BagReader) -> list[str]:
    """What was wrong with the input beyond the scans (each scan carries its own status): rejected
    sensor samples per topic, manual priors that matched no scan, the bag's read error."""
    out = list(session.sensors.checks.lines())
    st = session.state
    scans = [(s.index, int(s.stamp_ns)) for s in st.scans] if st is not None else []
    out += unused_priors(session.manual, scans)
    if reader.error:
        out.append(f"bag damaged: {reader.error}; the messages before the damage were processed")
    return out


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
        "input_warnings": poses.get("input_warnings", []),
    }
    summary["ok"] = summary["registered"] == summary["scans"] and not bag_error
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
    bag,
    out_dir,
    params_file=None,
    priors_file=None,
    progress: bool = True,
    control_points_file=None,
    scan_cache: bool = True,
) -> dict:
    """The offline command: the same core in one process, deterministic (same input, same output).
    ``control_points_file`` (CSV name,x,y,z[,sigma]) overrides the parameter ``control_points.file``.
    ``scan_cache``: the reduced scans and ICP models in a per-scan file cache under ``out_dir/.scan_cache``
    (removed at the end), only the working set in memory (io/scan_store.py); False: all in memory."""
    # the configuration first (params, control points, priors: each error names its file and line), then
    # the bag (a path that cannot be a bag: BagError), all before anything is written
    out = Path(out_dir)
    params = load_params(params_file)
    if control_points_file:
        params["control_points"] = {**(params.get("control_points") or {}), "file": str(control_points_file)}
    session = Session(params, load_priors(priors_file), scan_store=out / ".scan_cache" if scan_cache else None)
    reader = BagReader(bag, INPUT_TOPICS)
    out.mkdir(parents=True, exist_ok=True)
    bar = _progress_bar(bag) if progress else None
    t_start = time.perf_counter()
    try:
        with BagWriter(out / "session.mcap") as w:
            _run(session, reader, w, bar)
    finally:
        session.close()
    if bar is not None:
        bar.close()
    poses = session.poses_json()
    poses["input_warnings"] = input_warnings(session, reader)
    write_json(out / "poses.json", poses)
    write_json(out / "registrations.json", session.registrations_json())
    write_report(out / "report.html", session)
    summary = _summary(session, bag, out, poses, time.perf_counter() - t_start, reader.error)
    write_json(
        out / "timing.json",
        {"scans": [t.__dict__ | {"total_s": t.total_s} for t in session.timings], "summary": summary},
    )
    return summary
