"""The block adjustment's cost per scan along a long campaign: the network's growth replayed scan by scan.

    .venv/bin/python bench/adjustment_growth.py [--session /tmp/scale/full/long_building_1000/session.mcap]
        [--setups 550] [--synthetic 1000] [--profile-at 500] [--json FILE]

Replay (``--session``): the priors (/tls/prealignment) and accepted registrations (/tls/registrations) a
``process`` run of long_building_1000 recorded (bench/long_campaign.py --keep-bag; read with
long_campaign_height.py ``read_session``, cached next to ``--cache``) enter a core/network ``Network`` in
their order, the same calls app/session.py makes after each scan (``add_scan``, ``add_registration``
with the new scan started at its reference's pose times the registration, ``add_inclination``, then
``Network.adjust``), and the process CPU time of every ``adjust`` is kept. No ICP: what the ICP accepted is
replayed as it was.

Synthetic (``--synthetic N``): a building's floors as a serpentine of corridors (rows of 100 setups 2 m
apart, rows 10 m apart, alternating direction), each setup registered to its two predecessors and every
10th setup through a door to the nearest setup of the previous row (a loop per door); registrations and
inclinations drawn from their stated covariances about the truth. The adjusted poses of the last scan are
held against the truth: confidently wrong = error > 5 sigma on a component of the stated covariance and
> 5 mm / 0.05 deg.

Each network is grown once per ``--growth`` (``adjustment.full_every_growth``: 0 = a full adjustment
after every scan, the code before issue 21's flat cost; > 0: local adjustments between full ones,
core/adjustment/local_adjustment.py), and ended with the full adjustment a run ends with
(Session.settle). Printed: CPU per adjustment (means over setups 10-19, 540-549, 990-999 where there are),
the trend, how many adjustments were local and why the others were full, the final state of each growth
against that of the first (poses, covariances, statuses), the confidently wrong count against the truth
(synthetic: every 25th state in full and every local state's new scans), and a cProfile of the
adjustments at ``--profile-at`` and the scan after.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import math
import pickle
import pstats
import sys
import time
from pathlib import Path

import numpy as np

BENCH = Path(__file__).resolve().parent
REPO = BENCH.parent
sys.path.insert(0, str(BENCH))
sys.path.insert(0, str(REPO))

DEG = math.pi / 180.0
SESSION = Path("/tmp/scale/full/long_building_1000/session.mcap")
PARAMS = Path("/tmp/scale/full/params_auto.yaml")


# ------------------------------------------------------------------ the networks
def recorded(session: Path, cache: Path | None) -> dict:
    """{'priors': {i: (T, C)}, 'regs': {(a, b): (T, C)}, 'start': {i: T}} of a recorded session (cached)."""
    if cache is not None and cache.exists():
        return pickle.loads(cache.read_bytes())
    from long_campaign_height import read_session

    poses, priors, regs = read_session(session)
    d = {"priors": priors, "regs": regs, "start": {0: poses[0][0]}}
    if cache is not None:
        cache.parent.mkdir(parents=True, exist_ok=True)
        cache.write_bytes(pickle.dumps(d))
    return d


def synthetic(n: int, seed: int = 1, row: int = 100) -> dict:
    """A serpentine corridor network with doors between the rows (see the module docstring), with truth."""
    from tls_registration.core.transforms import from_xyz_rpy, rpy_of

    rng = np.random.default_rng(seed)
    truth = {}
    for i in range(n):
        r, c = divmod(i, row)
        x = 2.0 * (c if r % 2 == 0 else row - 1 - c)
        truth[i] = from_xyz_rpy(
            [x, 10.0 * r, rng.normal(0, 0.02)], [rng.normal(0, 0.003), rng.normal(0, 0.003), rng.uniform(-np.pi, np.pi)]
        )
    sd = np.array([1e-3, 1e-3, 1e-3, 0.005 * DEG, 0.005 * DEG, 0.01 * DEG])
    C_reg = np.diag(sd**2)
    incl = (0.047e-3) ** 2

    def reg(a, b):
        from tls_registration.core.transforms import boxplus

        # the measurement M with T_true = boxplus(M, e), e ~ N(0, C_reg)
        return boxplus(np.linalg.inv(truth[a]) @ truth[b], -rng.normal(0, sd)), C_reg

    regs = {}
    for i in range(1, n):
        for a in (i - 1, i - 2):
            if a >= 0:
                regs[(a, i)] = reg(a, i)
        r, c = divmod(i, row)
        if r > 0 and c % 10 == 5:  # a door to the row before: its nearest setup
            a = (r - 1) * row + (row - 1 - c)
            regs[(a, i)] = reg(a, i)
    priors = {}
    for i in range(n):
        T = truth[i].copy()
        ro, pi, ya = rpy_of(T)
        T = from_xyz_rpy(
            T[:3, 3] + rng.normal(0, 0.05, 3), [ro + rng.normal(0, 0.047e-3), pi + rng.normal(0, 0.047e-3), ya]
        )
        C = np.diag([0.05**2] * 3 + [incl, incl, (1 * DEG) ** 2])
        priors[i] = (T, C)
    return {"priors": priors, "regs": regs, "start": {0: truth[0]}, "truth": truth}


# ------------------------------------------------------------------ the replay
def replay(net_data: dict, n: int, params: dict, profile_at: int | None = None, on_scan=None):
    """The network's growth scan by scan; returns (cpu seconds per adjustment by scan, last state, profile
    text). ``on_scan(i, state)`` after every adjustment (for the tests)."""
    from tls_registration.core.network import Network

    priors, regs = net_data["priors"], net_data["regs"]
    into: dict = {}
    for (a, b), v in regs.items():
        into.setdefault(max(a, b), []).append(((a, b), v))
    net = Network(params)
    cpu, prof_text, state = {}, "", None
    for i in range(n):
        T, C = priors[i]
        net.add_scan(i, i, T, C)
        if i == 0:
            net.add_inclination(0, T, C, measured=True)
            net.set_datum(0, net_data["start"][0])
        else:
            for (a, b), (Tab, Cab) in into.get(i, ()):
                if a >= n or b >= n:
                    continue
                ref = net.ba.poses.get(a)
                start = ref @ Tab if (ref is not None and b == i) else None
                net.add_registration(a, b, Tab, Cab, {"values": {"status": "accepted"}}, T_b_initial=start)
            net.add_inclination(i, T, C, measured=True)
        prof = cProfile.Profile() if profile_at is not None and i in (profile_at, profile_at + 1) else None
        c0 = time.process_time()
        if prof is not None:
            prof.enable()
        state = net.adjust()
        if prof is not None:
            prof.disable()
        cpu[i] = time.process_time() - c0
        if prof is not None:
            s = io.StringIO()
            pstats.Stats(prof, stream=s).sort_stats("cumulative").print_stats(24)
            prof_text += f"scan {i}, {state.adjustment.get('mode')} adjustment, {cpu[i]:.3f} s CPU:\n" + s.getvalue()
        if on_scan is not None:
            on_scan(i, state)
    return cpu, state, prof_text, net


def settle(net):
    """The full adjustment at the end of a run (app/session.py Session.settle) and its CPU time."""
    if net.settled:
        return None, 0.0
    c0 = time.process_time()
    st = net.adjust(full=True)
    return st, time.process_time() - c0


def wrong_count(state, truth: dict) -> dict:
    """The adjusted poses against the truth (datum: scan 0 = truth 0): RMS, confidently wrong."""
    from tls_registration.core.transforms import delta

    errs, wrong = [], 0
    for s in state.scans:
        if s.index == 0 or s.T is None or s.covariance is None or s.index not in truth:
            continue
        e = delta(truth[s.index], s.T)
        sig = np.sqrt(np.maximum(np.diag(s.covariance), 1e-30))
        if np.max(np.abs(e / sig)) > 5.0 and (np.linalg.norm(e[:3]) > 0.005 or np.linalg.norm(e[3:]) > 0.05 * DEG):
            wrong += 1
        errs.append(np.linalg.norm(e[:3]))
    return {"rms_mm": float(np.sqrt(np.mean(np.square(errs))) * 1e3), "wrong": wrong, "n": len(errs)}


def window(cpu: dict, lo: int) -> float | None:
    v = [cpu[i] for i in range(lo, lo + 10) if i in cpu]
    return float(np.mean(v)) if len(v) == 10 else None


def pose_diff(a, b) -> dict:
    """Two final network states: largest pose difference (mm, mrad), largest covariance difference
    (relative to the largest entry), statuses and reasons the same."""
    from tls_registration.core.transforms import delta

    dt = dr = dc = 0.0
    same = reasons = 0
    for x, y in zip(a.scans, b.scans):
        same += x.status == y.status
        reasons += x.reason == y.reason
        if x.T is not None and y.T is not None:
            e = delta(x.T, y.T)
            dt, dr = max(dt, float(np.linalg.norm(e[:3]))), max(dr, float(np.linalg.norm(e[3:])))
        if x.covariance is not None and y.covariance is not None:
            dc = max(dc, float(np.max(np.abs(x.covariance - y.covariance)) / max(np.max(np.abs(x.covariance)), 1e-30)))
    rs = sum(x.status == y.status for x, y in zip(a.registrations, b.registrations))
    return {
        "pose_mm": dt * 1e3,
        "rotation_mrad": dr * 1e3,
        "covariance_rel": dc,
        "scan_status_same": f"{same}/{len(a.scans)}",
        "scan_reason_same": f"{reasons}/{len(a.scans)}",
        "registration_status_same": f"{rs}/{len(a.registrations)}",
    }


KINDS = (
    ("|w|", "a new observation's |w| over the critical value"),
    ("disagree", "misclosure against the network (prior test)"),
    ("loop closes", "a loop closes"),
    ("shrank", "a reference's sigma shrank (a loop)"),
    ("moved", "a reference moved over the tolerance"),
    ("not connected", "new scans not connected (an island)"),
)


def reason_kind(r: str | None) -> str:
    """Why a full adjustment ran, in a few words (None: the period, or the network before its first one)."""
    if not r:
        return "period"
    return next((k for key, k in KINDS if key in r), r[:60])


def summary(name: str, growth: float, cpu: dict, state, modes: list, wall: float, final_cpu: float) -> dict:
    from collections import Counter

    st = Counter(s.status for s in state.scans)
    rs = Counter(r.status for r in state.registrations)
    why = Counter(reason_kind(r) for m, r in modes if m == "full")
    return {
        "network": name,
        "growth": growth,
        "scans": len(state.scans),
        "windows": {k: window(cpu, k) for k in (10, 540, 990)},
        "trend": {k: window(cpu, k) for k in range(10, max(cpu) + 1, 50) if window(cpu, k) is not None},
        "total_cpu_s": float(sum(cpu.values())),
        "final_full_cpu_s": final_cpu,
        "wall_s": wall,
        "local": sum(1 for m, _ in modes if m == "local"),
        "full": sum(1 for m, _ in modes if m == "full"),
        "full_because": dict(why.most_common(8)),
        "scan_status": dict(st),
        "registration_status": dict(rs),
        "global_test": state.global_test.get("text", "")[:120],
    }


def f3(x):
    return "-" if x is None else f"{x:.3f}"


def row(r: dict) -> str:
    w = r["windows"]
    last = 990 if w[990] else 540
    ratio = f"{w[last] / w[10]:.2f} ({last}-{last + 9})" if w[last] and w[10] else "-"
    return (
        f"| {r['network']} | {r['growth']:g} | {f3(w[10])} | {f3(w[540])} | {f3(w[990])} | {ratio} | "
        f"{r['local']} / {r['full']} | {r['final_full_cpu_s']:.2f} | {r['total_cpu_s']:.0f} |"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--session", default=str(SESSION))
    ap.add_argument("--cache", default="/tmp/flat/recorded_network.pkl")
    ap.add_argument("--params", default=str(PARAMS))
    ap.add_argument("--setups", type=int, default=550, help="replay the first N setups of the session (0: none)")
    ap.add_argument("--synthetic", type=int, default=0, help="also a synthetic corridor network of N setups")
    ap.add_argument("--growth", type=float, nargs="+", default=[0.0, 0.02], help="adjustment.full_every_growth")
    ap.add_argument("--profile-at", type=int, default=500)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()

    from tls_registration.io.params import load_params

    base = load_params(a.params) if Path(a.params).exists() else {}
    nets = []
    if a.setups:
        data = recorded(Path(a.session), Path(a.cache) if a.cache else None)
        nets.append((f"recorded long_building_1000, first {min(a.setups, len(data['priors']))}", data))
    if a.synthetic:
        nets.append((f"synthetic corridors, {a.synthetic}", synthetic(a.synthetic)))
    results, profiles, compare = [], {}, {}
    for name, data in nets:
        n = len(data["priors"]) if "truth" in data else min(a.setups, len(data["priors"]))
        finals = []
        for g in a.growth:
            params = {**base, "adjustment": {**(base.get("adjustment") or {}), "full_every_growth": g}}
            modes, wrong = [], {"checked": 0, "wrong": 0}
            truth = data.get("truth")

            def each(i, st, modes=modes, wrong=wrong, truth=truth):
                modes.append((st.adjustment.get("mode"), st.adjustment.get("full_because")))
                if truth is None:
                    return
                new = st.adjustment.get("local", {}).get("new_scans")
                if new is None and i % 25:
                    return
                keep = None if new is None else {int(k) for k in new}
                sub = [s for s in st.scans if keep is None or s.index in keep]
                w = wrong_count(type(st)(sub, [], {}, {}), truth)
                wrong["checked"] += w["n"]
                wrong["wrong"] += w["wrong"]

            t0 = time.perf_counter()
            cpu, state, prof, net = replay(data, n, params, a.profile_at if a.profile_at < n else None, each)
            fin, fcpu = settle(net)
            state = fin or state
            r = summary(name, g, cpu, state, modes, time.perf_counter() - t0, fcpu)
            if truth is not None:
                r["truth"] = wrong_count(state, truth) | {"along_the_way": wrong}
            r["cpu"] = {int(k): v for k, v in cpu.items()}
            results.append(r)
            profiles[f"{name}, full_every_growth {g:g}"] = prof
            finals.append((g, state))
        for g, st in finals[1:]:
            compare[f"{name}: growth {g:g} against {finals[0][0]:g}"] = pose_diff(finals[0][1], st)
    print("CPU per adjustment [s] (process time of Network.adjust after each scan), means over ten setups:\n")
    print(
        "| network | full_every_growth | setups 10-19 | 540-549 | 990-999 | ratio (last / 10-19) | "
        "adjustments local / full | final full adjustment [s] | CPU of the whole replay [s] |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for r in results:
        print(row(r))
    for r in results:
        print(
            f"\n{r['network']}, full_every_growth {r['growth']:g}: trend (mean over ten from k) "
            + "; ".join(f"{k}: {v:.3f}" for k, v in r["trend"].items())
            + f". Full adjustments because: {r['full_because']}. Final: scans {r['scan_status']}, registrations "
            f"{r['registration_status']}; {r['global_test']}"
            + (
                f"; against the truth RMS {r['truth']['rms_mm']:.2f} mm, confidently wrong {r['truth']['wrong']} of "
                f"{r['truth']['n']} (along the way: {r['truth']['along_the_way']['wrong']} of "
                f"{r['truth']['along_the_way']['checked']} poses checked)"
                if "truth" in r
                else ""
            )
        )
    print("\nFinal state (after the run's closing full adjustment) against the first growth setting:\n")
    for k, v in compare.items():
        print(f"- {k}: {v}")
    for name, p in profiles.items():
        if p:
            print(f"\ncProfile, {name} (cumulative, top):\n```")
            print("\n".join(line for line in p.strip().splitlines() if line.strip()))
            print("```")
    if a.json:
        Path(a.json).write_text(json.dumps({"results": results, "compare": compare}, indent=1, default=str))


if __name__ == "__main__":
    main()
