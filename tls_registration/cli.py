"""tls-registration: the command line.

tls-registration process BAG --out DIR [--params FILE] [--priors FILE] [--control-points CSV] [--in-memory]
                                                                         offline, one process, deterministic
tls-registration reprocess DIR --out DIR [--workers N | --scheduler tcp://host:8786] [--pairs registrations|overlap]
                                                                         a finished project's registrations as Dask
                                                                         tasks, the block adjustment central
tls-registration run [--bag BAG] [--out DIR] [--params FILE] [--rate R] [--control-points CSV]
                                                                         the node graph as separate processes
tls-registration simulate --scene NAME|FILE --out BAG --seed N [--points-per-scan N] [--profile NAME|random]
tls-registration evaluate DIR --truth BAG                                 per-scan errors vs ground truth
tls-registration ingest-files FILE... [--out BAG] | --watch DIR           scan files -> an input bag
tls-registration demo                                                     run the bundled demo bag and evaluate
tls-registration recover BAG [--out FILE]                                 a damaged MCAP -> a complete one
tls-registration config [--params FILE] [--dump]                          check a params file / write the
                                                                         effective configuration with every default
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import asdict
from pathlib import Path

from . import heap

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

REPO = Path(__file__).resolve().parent.parent
MAX_RAYS = 50_000_000  # simulate: rays per scan without an explicit --points-per-scan
#: sim/scanner_profiles.py profile_names(), spelled out so that the command line starts without numpy (a test
#: checks the two agree)
PROFILE_NAMES = (
    "default",
    "phase_scanner_5m",
    "pulsed_survey",
    "compact_50m",
    "robot_sick_half_sphere",
    "mobile_multibeam_16",
    "mobile_multibeam_32",
    "mobile_multibeam_64",
    "random",
)
DEMO_BAG = REPO / "bags" / "demo_two_rooms.mcap"
DEMO_PARAMS = REPO / "config" / "small_interior.yaml"


def _default_params() -> Path | None:
    if DEMO_PARAMS.exists():
        return DEMO_PARAMS
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("tls_registration")) / "config" / "small_interior.yaml"
    except Exception:
        return None


def cmd_process(a) -> int:
    """Exit 0: every scan placed (registered or flagged); 1: some scan failed or the bag was damaged
    (poses.json says which and why); 2: bad input (a bag, params or priors file that cannot be used:
    one line on stderr)."""
    from .app.offline import process_bag

    summary = process_bag(
        a.bag,
        a.out,
        params_file=a.params,
        priors_file=a.priors,
        progress=not a.quiet,
        control_points_file=a.control_points,
        scan_cache=not a.in_memory,
    )
    print(json.dumps(summary, indent=1))
    for line in summary.get("input_warnings", []):
        print(f"tls-registration process: warning: {line}", file=sys.stderr)
    if summary["registered"] < summary["scans"]:
        print(
            f"tls-registration process: {summary['registered']} of {summary['scans']} scans placed, "
            f"{summary['failed']} failed (reasons in {Path(a.out) / 'poses.json'})",
            file=sys.stderr,
        )
    return 0 if summary.get("ok", True) else 1


def cmd_reprocess(a) -> int:
    """Exit 0: every scan placed; 1: some scan failed (poses.json says which and why); 2: bad input."""
    from .app.reprocess import reprocess

    r = reprocess(
        a.dir,
        a.out,
        bag=a.bag,
        params_file=a.params,
        workers=a.workers,
        scheduler=a.scheduler,
        pairs=a.pairs,
        start_sigma_m=a.start_sigma_mm / 1e3,
        start_sigma_deg=a.start_sigma_deg,
    )
    print(json.dumps(r.summary, indent=1))
    s = r.summary
    if s["registered"] < s["scans"]:
        print(
            f"tls-registration reprocess: {s['registered']} of {s['scans']} scans placed "
            f"(reasons in {Path(a.out) / 'poses.json'})",
            file=sys.stderr,
        )
        return 1
    return 0


def count_scans(bag) -> int:
    from .io.bags import BagReader

    return sum(1 for _ in BagReader(bag, ["/scanner/points"]))


def wait_for_results(out: Path, n_scans: int, timeout: float, graph=None, watch=None) -> bool:
    """Wait until poses.json lists ``n_scans`` scans with a final status (none pending); ``watch``: the
    supervision step (a node that dies meanwhile is restarted), stop early once a node is given up."""
    deadline = time.monotonic() + timeout
    poses = out / "poses.json"
    while time.monotonic() < deadline:
        if poses.exists():
            try:
                d = json.loads(poses.read_text())
                done = [s for s in d["scans"] if s["status"] != "pending"]
                if len(d["scans"]) >= n_scans and len(done) >= n_scans and d.get("final", True):
                    return True
            except (ValueError, KeyError):
                pass
        if watch is not None:
            watch.step()
        if graph is not None and graph.given_up():
            print(f"nodes given up: {graph.given_up()}; alive {graph.alive()}", file=sys.stderr)
            return False
        time.sleep(0.25)
    return False


def _run_domain(a) -> int:
    """--domain-id, else ROS_DOMAIN_ID of the environment, else one picked from the process id."""
    from .launcher import domain_from_env

    if a.domain_id is not None:
        return a.domain_id
    env = domain_from_env()
    return env if env is not None else (os.getpid() % 200) + 20


def _stop_on_signals():
    """Ctrl-C (SIGINT), SIGTERM and SIGHUP stop `run` (the graph is stopped in order, no child left; exit
    code 1); a second signal while stopping is ignored."""
    import signal

    from .interrupt import StopInterrupt

    def handler(signum, _frame):
        for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            signal.signal(s, signal.SIG_IGN)
        raise StopInterrupt(signal.Signals(signum).name)

    for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(s, handler)


def _start_graph(a, g, out: Path, params) -> None:
    from .launcher import GRAPH

    if a.record:
        for old in out.glob("session*.mcap"):
            old.unlink()
        g.start("mcap_recorder", params={"output": str(out / "session.mcap")}, supervise=True)
    if getattr(a, "display", False):
        token = __import__("secrets").token_urlsafe(24)  # as Jupyter: the page's writes need it
        g.start(
            "field_display",
            params={"port": a.display_port, "host": a.display_host, "token": token},
            supervise=True,
        )
        print(f"field display on http://{a.display_host}:{a.display_port}/?token={token}")
    for name in GRAPH:
        extra = {"output_dir": str(out)} if name == "block_adjuster" else {}
        # a restarted prealignment takes the sensor data it missed from the recording, a restarted scan_ingest
        # the project voxel
        if name in ("prealignment", "scan_ingest") and a.record:
            extra["sensor_history"] = str(out / "session.mcap")
        if name == "block_adjuster" and getattr(a, "control_points", None):
            extra["control_points.file"] = str(Path(a.control_points).resolve())
        g.start(name, params_file=params, params=extra, supervise=True)
    for p in g.procs:
        print(f"started {p.name} (pid {p.proc.pid})", flush=True)


def _check_params_file(params) -> None:
    """The params file as each node of the graph will read it, checked before any starts (io/params.py,
    core/settings.py): a bad file is one line from `run` (exit 2), not a traceback in every node's log and
    a graph that waits for nodes that keep dying."""
    from .core.settings import check_params
    from .io.params import load_params
    from .launcher import GRAPH

    for node in GRAPH:
        check_params(load_params(params, node))


def cmd_run(a) -> int:
    """The graph as separate processes, supervised (launcher.py): a node that dies is restarted and
    reported; SIGTERM / SIGHUP / Ctrl-C stop every node."""
    from .launcher import Graph, RestartPolicy, StatusReporter, graph_env

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    for f in ("poses.json", "registrations.json"):
        (out / f).unlink(missing_ok=True)
    params = a.params or _default_params()
    _check_params_file(params)
    domain = _run_domain(a)
    ns = getattr(a, "namespace", None) or ""
    g = Graph(
        graph_env(domain),
        log_dir=out / "logs",
        policy=RestartPolicy(max_restarts=getattr(a, "max_restarts", 3)),
        ros_args=["-r", f"__ns:={ns}"] if ns else [],
    )
    print(
        f"starting the graph on ROS_DOMAIN_ID={domain} "
        f"(discovery {g.env['ROS_AUTOMATIC_DISCOVERY_RANGE']}), params {params}, logs in {out / 'logs'}"
        + (f", namespace {ns}" if ns else "")
    )
    _stop_on_signals()
    ok = True
    reporter = None
    codes: dict[str, int] = {}
    try:
        reporter = _reporter(StatusReporter, domain, ns)
        _start_graph(a, g, out, params)
        watch = _Supervision(g, reporter)
        if a.bag:
            ok = _replay(a, g, out, watch)
        else:
            print("graph running; Ctrl-C to stop")
            while g.alive() and not g.given_up():
                watch.step()
                time.sleep(0.5)
    except KeyboardInterrupt as e:
        print(f"stopping ({e or 'SIGINT'})", flush=True)
        ok = False
    finally:
        codes = g.stop(timeout=10.0)  # a node in the middle of an ICP on a loaded machine
        print("stopped: " + ", ".join(f"{k} rc={v}" for k, v in codes.items()))
        if reporter is not None:
            reporter.close()
    restarted = {p.name: p.restarts for p in g.procs if p.restarts}
    if restarted:
        print("restarted: " + ", ".join(f"{k} x{v}" for k, v in restarted.items()))
    return 0 if ok and not g.given_up() and all(c == 0 for c in codes.values()) else 1


def _reporter(cls, domain, ns):
    try:
        return cls(domain, ns)
    except Exception as e:  # rclpy unusable here: the events still go to the log
        print(f"supervision events not published on tls/network/status: {type(e).__name__}: {e}", file=sys.stderr)
        return None


class _Supervision:
    """One supervision step: restart what died, print and publish what happened."""

    def __init__(self, g, reporter):
        self.g, self.reporter = g, reporter

    def step(self):
        for ev in self.g.supervise():
            print(f"supervisor: {ev.text}", flush=True)
            if self.reporter is not None:
                try:
                    self.reporter.report(ev)
                except Exception as e:
                    print(f"supervisor: cannot publish the event: {type(e).__name__}: {e}", file=sys.stderr)


def _replay(a, g, out: Path, watch) -> bool:
    """Replay the bag and wait for every scan's final status. The player stays up after its last message
    (stopped with the graph): its latched last scans reach a scan_ingest restarted after the playback."""
    n = count_scans(a.bag)
    print(f"replaying {a.bag} ({n} scans) at rate {a.rate}")
    p = g.start(
        "bag_player",
        params={
            "bag": str(Path(a.bag).resolve()),
            "rate": float(a.rate),
            "wait_for_subscribers": 2 if a.record else 1,
            "wait_timeout_s": 30.0,
            "shutdown_when_done": False,
        },
    )
    print(f"started bag_player (pid {p.proc.pid})", flush=True)
    t0 = time.monotonic()
    last = -1
    while p.proc.poll() is None and not _played(p):
        watch.step()
        time.sleep(0.5)
        k = _progress(out)
        if k != last:
            print(f"  {time.monotonic() - t0:6.1f} s  {k}/{n} scans done", flush=True)
            last = k
    ok = wait_for_results(out, n, a.timeout, g, watch)
    time.sleep(1.0)  # the last adjustment's messages reach the recorder
    print(f"  {time.monotonic() - t0:6.1f} s  {_progress(out)}/{n} scans done" + ("" if ok else " (timed out)"))
    return ok


def _played(p) -> bool:
    """Whether the player's log says the playback is over."""
    try:
        text = p.log.read_bytes() if p.log is not None else b""
        return b"playback finished" in text or b"playback failed" in text
    except OSError:
        return False


def _progress(out: Path) -> int:
    try:
        d = json.loads((out / "poses.json").read_text())
        return sum(1 for s in d["scans"] if s["status"] != "pending")
    except (OSError, ValueError, KeyError):
        return 0


def cmd_simulate(a) -> int:
    from .sim.bag import write_campaign_bag
    from .sim.campaign import simulate_campaign
    from .sim.scanner_profiles import get_profile

    if not Path(a.scene).is_file() and a.scene not in _scene_names():
        raise ValueError(f"unknown scene {a.scene!r} (built-in: {', '.join(_scene_names())}; or a scene YAML file)")
    from .sim.sensor_profiles import sensor_profile

    sensors = sensor_profile(a.sensor_profile, a.seed)
    prof = get_profile(a.profile, a.seed)
    cfg = prof.scanner
    if a.points_per_scan is not None:
        cfg.points_per_scan = int(a.points_per_scan)
    rows, cols = cfg.grid_shape()
    if rows * cols > MAX_RAYS and a.points_per_scan is None:
        raise ValueError(
            f"profile {prof.name}: {rows} x {cols} = {rows * cols / 1e6:.0f} M rays per scan at its angular step; "
            f"give --points-per-scan (at most {MAX_RAYS / 1e6:.0f} M without it)"
        )
    print(f"scanner profile {prof.summary()}")
    t0 = time.perf_counter()
    camp = simulate_campaign(a.scene, seed=a.seed, scanner=cfg, sensor_config=sensors or None)
    t1 = time.perf_counter()
    counts = write_campaign_bag(camp, a.out)
    if a.profile != "default":  # the profile and its noise model (the truth for a noise estimate)
        pf = Path(a.out).with_suffix(".scanner_profile.json")
        pf.write_text(json.dumps(prof.to_dict(), indent=1))
        print(f"scanner profile: {pf}")
    if getattr(camp, "control_points", None):
        cp = Path(a.out).with_suffix(".control_points.csv")
        crs = getattr(a, "control_points_crs", None)
        camp.write_control_points_csv(
            cp, crs=crs, roles={c["name"]: "control" for c in camp.control_points} if crs else None
        )
        print(f"control points: {cp}" + (f" ({crs}; site: {asdict(camp.site)})" if crs else ""))
    print(
        f"simulated {len(camp.scans)} setups of scene {camp.scene_name} in {t1 - t0:.1f} s; wrote {a.out} "
        f"({Path(a.out).stat().st_size / 1e6:.1f} MB): " + ", ".join(f"{k} {v}" for k, v in counts.items())
    )
    return 0


def cmd_evaluate(a) -> int:
    from .core.evaluation import evaluate, format_table
    from .io.results import read_poses
    from .sim.bag import read_truth

    poses = read_poses(Path(a.dir) / "poses.json")
    truth = read_truth(a.truth)
    rows, summary = evaluate(poses["scans"], truth)
    print(format_table(rows, summary))
    ok = summary["registered"] == len(truth) == summary["scans"]
    if a.max_rms_mm is not None and (summary["rms_translation_mm"] or 1e9) > a.max_rms_mm:
        ok = False
    if a.max_rms_deg is not None and (summary["rms_rotation_deg"] or 1e9) > a.max_rms_deg:
        ok = False
    if a.json:
        Path(a.json).write_text(json.dumps(summary, indent=1))
    return 0 if ok else 1


def cmd_ingest_files(a) -> int:
    from .io.scan_sources import ingest_files, watch_to_bag

    kw = dict(frame_id=a.frame_id, period_s=a.period, chunk_points=a.chunk_points)
    log = None if a.quiet else (lambda s: print(s, file=sys.stderr))
    if a.watch:
        r = watch_to_bag(a.watch, a.out, settle_s=a.settle, idle_exit_s=a.idle_exit, log=log, **kw)
    elif a.files:
        r = ingest_files(a.files, a.out, log=log, **kw)
    else:
        raise ValueError("give scan files or --watch DIR")
    print(json.dumps({"out": r["out"], "scans": len(r["scans"]), "failed": r["failed"]}, indent=1))
    return 1 if r["failed"] else 0


def cmd_demo(a) -> int:
    out = Path(a.out)
    rc = cmd_run(
        argparse.Namespace(
            bag=str(DEMO_BAG),
            out=str(out),
            params=str(DEMO_PARAMS),
            rate=a.rate,
            domain_id=a.domain_id,
            record=True,
            timeout=120.0,
            display=False,
            control_points=None,
        )
    )
    print()
    rc2 = cmd_evaluate(
        argparse.Namespace(dir=str(out), truth=str(DEMO_BAG), max_rms_mm=5.0, max_rms_deg=0.02, json=None)
    )
    print(f"\nresults in {out}: poses.json, registrations.json, report.html, session.mcap")
    return rc or rc2


def cmd_export(a) -> int:
    """A result folder's registered scans (or poses) into E57, LAS/LAZ, PTX, CloudCompare or CSV."""
    from .io.export import export_result

    log = None if a.quiet else (lambda s: print(s, file=sys.stderr))
    info = export_result(
        a.dir,
        a.to,
        out=a.out,
        crs=a.crs,
        scan_ids=a.scans,
        voxel=a.voxel,
        bag=a.bag,
        rigid_tolerance_m=a.rigid_tolerance / 1000.0,
        las_scale=a.las_scale,
        log=log,
    )
    print(
        f"exported {len(info['scans'])} scans, {info['points']} points from {info['source']} "
        f"in frame {info['frame']} to {info['out']}"
    )
    if info["not_placed"]:
        print(f"not placed (not exported): {', '.join(info['not_placed'])}")
    return 0


def cmd_recover(a) -> int:
    """A damaged MCAP (a killed recorder's) rewritten into a complete one (io/recover.py)."""
    from .io.recover import recover

    rep = recover(a.bag, a.out)
    print(rep.summary())
    return 0


def cmd_config(a) -> int:
    """Check every key of a params file (none: the defaults); ``--dump`` writes the effective
    configuration, every default included, as a params file to stdout."""
    # imported here, as in every command: the core's numpy / scipy stay out of the command line's start-up
    from .core.settings import Settings
    from .io.params import load_params, settings_file_text

    settings = Settings.from_params(load_params(a.params))
    if a.dump:
        sys.stdout.write(settings_file_text(settings, a.params or "the defaults"))
    else:
        vox = "scene_preset auto: chosen from the first scan" if settings.scene.auto else f"{settings.voxel_size} m"
        print(f"{a.params or 'the defaults'}: every parameter valid (voxel {vox})", file=sys.stderr)
    return 0


def _version() -> str:
    from . import __version__

    return __version__


def _scene_names() -> list[str]:
    from .sim.scenes import list_scenes

    return list_scenes()


def _wants_help(argv, cmd: str) -> bool:
    """Whether this command line asks for ``cmd``'s help (the scene list imports the simulator: only then)."""
    args = sys.argv[1:] if argv is None else list(argv)
    return cmd in args and ("-h" in args or "--help" in args)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="tls-registration", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = ap.add_subparsers(dest="cmd", required=True)
    _add_process_parser(sub)
    _add_reprocess_parser(sub)
    _add_run_parser(sub)
    _add_simulate_parser(sub, argv)
    _add_evaluate_parser(sub)
    _add_ingest_files_parser(sub)
    _add_demo_parser(sub)
    _add_export_parser(sub)
    _add_config_parser(sub)
    _add_recover_parser(sub)
    a = ap.parse_args(argv)
    heap.configure()
    try:
        return a.fn(a)
    except (FileNotFoundError, ValueError) as e:  # bad input: the message names the file, item or parameter
        print(f"tls-registration {a.cmd}: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    except (OSError, MemoryError) as e:
        print(f"tls-registration {a.cmd}: error: {type(e).__name__}: {e}", file=sys.stderr)
        return 2
    except Exception as e:  # a bug: one line (the traceback with TLS_REGISTRATION_TRACEBACK=1)
        if os.environ.get("TLS_REGISTRATION_TRACEBACK"):
            raise
        print(
            f"tls-registration {a.cmd}: internal error: {type(e).__name__}: {' '.join(str(e).split())} "
            "(please report it; TLS_REGISTRATION_TRACEBACK=1 shows where)",
            file=sys.stderr,
        )
        return 3


def _add_process_parser(sub) -> None:
    """The ``process`` subcommand's arguments: register a bag offline."""
    p = sub.add_parser("process", help="register a bag offline (one process, deterministic)")
    p.add_argument("bag", help="input bag (MCAP file or rosbag2 folder) with /scanner/points")
    p.add_argument("--out", required=True, help="result folder: poses.json, registrations.json, report.html, ...")
    p.add_argument("--params", help="params file (ROS 2 format; default: the built-in defaults)")
    p.add_argument("--priors", help="manual prealignment JSON")
    p.add_argument(
        "--control-points",
        metavar="CSV",
        help="control points name,x,y,z[,sigma] (m): check points after each adjustment, the "
        "report's residual table (sets the parameter control_points.file)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--in-memory",
        action="store_true",
        help="keep every reduced scan and ICP model in memory (default: a per-scan file cache under "
        "OUT/.scan_cache with only the working set in memory, removed at the end)",
    )
    p.set_defaults(fn=cmd_process)


def _add_reprocess_parser(sub) -> None:
    """The ``reprocess`` subcommand's arguments: a finished project's registrations on Dask."""
    p = sub.add_parser(
        "reprocess", help="re-run a finished project's pairwise registrations as Dask tasks, adjust once"
    )
    p.add_argument("dir", help="result folder of `process` (poses.json, registrations.json, session.mcap)")
    p.add_argument("--out", required=True, help="result folder of the reprocessing")
    p.add_argument("--bag", help="the input bag (default: the one the result folder's timing.json names)")
    p.add_argument("--params", help="params file (ROS 2 format; default: the built-in defaults)")
    p.add_argument(
        "--workers",
        type=int,
        default=0,
        help="local Dask worker processes (0: the tasks in this process, the single-process reference)",
    )
    p.add_argument("--scheduler", help="a running Dask scheduler, e.g. tcp://host:8786 (instead of --workers)")
    p.add_argument(
        "--pairs",
        choices=("registrations", "overlap"),
        default="registrations",
        help="the candidate pairs: those of registrations.json, or recomputed from the poses by overlap",
    )
    p.add_argument("--start-sigma-mm", type=float, default=50.0, help="1-sigma of each pair's start, per axis")
    p.add_argument("--start-sigma-deg", type=float, default=0.5, help="1-sigma of each pair's start rotation")
    p.set_defaults(fn=cmd_reprocess)


def _add_run_parser(sub) -> None:
    """The ``run`` subcommand's arguments: start the node graph, replaying a bag or beside a live driver."""
    p = sub.add_parser("run", help="start the node graph (and replay a bag)")
    p.add_argument("--bag", help="replay this bag into the graph (without: run next to a live scanner driver)")
    p.add_argument("--out", default="out/run", help="result folder (default %(default)s)")
    p.add_argument("--params", help="params file for every node (default: config/small_interior.yaml)")
    p.add_argument("--rate", type=float, default=1.0, help="replay speed, x real time (default %(default)s)")
    p.add_argument(
        "--domain-id", type=int, help="ROS_DOMAIN_ID of the graph (default: $ROS_DOMAIN_ID, else from the process id)"
    )
    p.add_argument("--namespace", help="ROS namespace of every node and topic (e.g. /site_a; default: none)")
    p.add_argument(
        "--max-restarts", type=int, default=3, help="restarts of a node that dies before the run fails (default 3)"
    )
    p.add_argument("--no-record", dest="record", action="store_false", help="do not record session.mcap")
    p.add_argument("--timeout", type=float, default=120.0, help="wait this long for the last scan after playback")
    p.add_argument("--control-points", metavar="CSV", help="control points for the block adjuster (as for process)")
    p.add_argument("--display", action="store_true", help="also start the field display (web page)")
    p.add_argument("--display-port", type=int, default=8765, help="field display port (default %(default)s)")
    p.add_argument("--display-host", default="127.0.0.1", help="0.0.0.0 to serve a tablet on the network")
    p.set_defaults(fn=cmd_run)


def _add_simulate_parser(sub, argv) -> None:
    """The ``simulate`` subcommand's arguments: simulate a campaign into a bag (the scene list in the help
    only when ``argv`` asks for it: it imports the simulator)."""
    p = sub.add_parser("simulate", help="simulate an acquisition campaign into an MCAP bag")
    p.add_argument(
        "--scene",
        required=True,
        help="a scene YAML file or a built-in scene"
        + (": " + ", ".join(_scene_names()) if _wants_help(argv, "simulate") else " (see simulate --help)"),
    )
    p.add_argument("--out", required=True, help="bag to write (MCAP); control points, if any, beside it (.csv)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default %(default)s): same seed, same bag")
    p.add_argument("--points-per-scan", type=int, help="rays per scan (sets the angular step; default: the profile's)")
    p.add_argument(
        "--sensor-profile",
        default="default",
        metavar="NAME",
        help="sensors of the simulator: default, issue23, consumer_mems, low_rate, high_rate, rtk, standalone, "
        "or random (drawn from --seed; see sim/sensor_profiles.py)",
    )
    p.add_argument(
        "--profile",
        default="default",
        choices=PROFILE_NAMES,
        help="scanner profile (sim/scanner_profiles.py; README 'Scanner profiles'): %(choices)s; 'random' draws "
        "one from issue 18's ranges with --seed (written to BAG's .scanner_profile.json with its noise model)",
    )
    p.add_argument(
        "--control-points-crs",
        metavar="EPSG:nnnn",
        help="write the scene's control points in this projected CRS (the scene's world frame is the ENU frame of "
        "its site reference) with the role 'control', for a georeferenced run (README 'Control points as the "
        "datum'); default: in the project frame, as check points",
    )
    p.set_defaults(fn=cmd_simulate)


def _add_evaluate_parser(sub) -> None:
    """The ``evaluate`` subcommand's arguments: per-scan errors against the simulated truth."""
    p = sub.add_parser("evaluate", help="per-scan errors against ground truth")
    p.add_argument("dir", help="result folder (poses.json)")
    p.add_argument("--truth", required=True, help="the simulated bag (holds the true poses)")
    p.add_argument("--max-rms-mm", type=float, help="exit 1 if the translation RMS exceeds this (mm)")
    p.add_argument("--max-rms-deg", type=float, help="exit 1 if the rotation RMS exceeds this (deg)")
    p.add_argument("--json", help="also write the summary to this JSON file")
    p.set_defaults(fn=cmd_evaluate)


def _add_ingest_files_parser(sub) -> None:
    """The ``ingest-files`` subcommand's arguments: scan files into an input bag."""
    p = sub.add_parser("ingest-files", help="scan files (E57, PTX, LAS/LAZ, PLY, PCD) -> an input bag for process/run")
    p.add_argument("files", nargs="*", help="scan files (several scans per E57 / PTX file are fine)")
    p.add_argument("--out", default="scans.mcap", help="input bag to write (default %(default)s)")
    p.add_argument("--watch", metavar="DIR", help="take new files from DIR as they appear, until Ctrl-C or --idle-exit")
    p.add_argument("--settle", type=float, default=2.0, help="--watch: read a file once unchanged this long (s)")
    p.add_argument("--idle-exit", type=float, help="--watch: stop after this many seconds without a new file")
    p.add_argument("--frame-id", default="scanner", help="sensor frame of the clouds")
    p.add_argument("--period", type=float, default=1.0, help="log-time spacing of the scans in the bag (s)")
    p.add_argument("--chunk-points", type=int, help="send scans larger than this as chunks (frame '#chunk=i/n')")
    p.add_argument("--quiet", action="store_true", help="no per-file log lines")
    p.set_defaults(fn=cmd_ingest_files)


def _add_demo_parser(sub) -> None:
    """The ``demo`` subcommand's arguments: the bundled demo through the node graph."""
    p = sub.add_parser("demo", help="replay the bundled demo through the node graph and print the errors")
    p.add_argument("--out", default="out/demo", help="result folder (default %(default)s)")
    p.add_argument("--rate", type=float, default=8.0, help="replay speed, x real time (default %(default)s)")
    p.add_argument("--domain-id", type=int, help="ROS_DOMAIN_ID of the graph (default: from the process id)")
    p.set_defaults(fn=cmd_demo)


def _add_export_parser(sub) -> None:
    """The ``export`` subcommand's arguments: a result folder's scans into the user's formats."""
    from .io.export import FORMATS  # kept out of start-up, as every command's imports

    p = sub.add_parser(
        "export",
        help="a result folder's registered scans into E57, LAS/LAZ, PTX, CloudCompare or CSV",
        description="Export the placed scans of a result folder (poses.json + the input bag or session.mcap). "
        "Writes an .export.json beside the output stating the frame, CRS and transformation.",
    )
    p.add_argument("dir", help="result folder of `process` / `run` (holds poses.json)")
    p.add_argument(
        "--to",
        required=True,
        choices=FORMATS,
        help="e57: one file, every scan with its pose; las/laz: one merged cloud (point source id = scan index); "
        "ptx: a file per scan, registration in the header; cloudcompare: a 4x4 matrix .txt per scan; "
        "csv: position, omega/phi/kappa and sigmas per scan",
    )
    p.add_argument("--out", help="output file (e57, las, laz, csv) or folder (ptx, cloudcompare); default DIR/export/")
    p.add_argument(
        "--crs",
        metavar="EPSG:nnnn",
        help="a projected CRS (UTM, a national grid), or 'site' for the params' site.crs: needs an ENU run or "
        "control points of role 'control' that tied the first-scan frame to the site",
    )
    p.add_argument("--scans", nargs="+", metavar="ID", help="only these scan ids (e.g. scan_0000 scan_0003)")
    p.add_argument("--voxel", type=float, metavar="V", help="keep one measured point per V m cube of each scan")
    p.add_argument("--bag", help="the input bag, if not the one named in DIR/timing.json (points as measured)")
    p.add_argument(
        "--rigid-tolerance",
        type=float,
        default=2.0,
        metavar="MM",
        help="with --crs: refuse an E57/PTX whose rigid per-scan pose is off the exact CRS transform by more (mm)",
    )
    p.add_argument("--las-scale", type=float, default=1e-4, help="LAS/LAZ coordinate resolution (m)")
    p.add_argument("--quiet", action="store_true", help="no per-scan progress lines")
    p.set_defaults(fn=cmd_export)


def _add_recover_parser(sub) -> None:
    p = sub.add_parser(
        "recover", help="rewrite a damaged MCAP (a killed recorder's: no end magic) into one the seeking readers open"
    )
    p.add_argument("bag", help="the damaged MCAP file")
    p.add_argument("--out", help="the recovered file (default: BAG's name with .recovered.mcap)")
    p.set_defaults(fn=cmd_recover)


def _add_config_parser(sub) -> None:
    """The ``config`` subcommand's arguments: check a params file or dump the effective configuration."""
    p = sub.add_parser("config", help="check a params file; --dump: the effective configuration with every default")
    p.add_argument("--params", help="params file (ROS 2 format; none: the defaults)")
    p.add_argument("--dump", action="store_true", help="write the effective configuration as a params file to stdout")
    p.set_defaults(fn=cmd_config)


if __name__ == "__main__":
    raise SystemExit(main())
