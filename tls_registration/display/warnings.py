"""The crew's warnings in plain words, with what to do about each, and the next-setup guidance of a dead
end.

One function per kind of warning, each reading the same :class:`Situation` (the scans, registrations and
plan positions of one snapshot); :func:`crew_warnings` composes them and lists the warnings by level
(2: needs a decision now, 1: worth a look), then by :data:`KIND_ORDER`, then the latest scans first.

A warning is a dict of compact keys for the page: ``k`` kind, ``lvl`` level, ``s`` the scan ids it is
about, ``t`` the text, ``g`` the guidance, ``at`` where to point on the plan (x, y) or None.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np

from ..core.scan import PLACED
from .network import AXIS, R_WEAK, RegView, ScanView, as_float, scan_order, translation_axis
from .plan import plan_axis, plan_direction

#: warnings of one level are listed in this order (what needs a decision on site first)
KIND_ORDER = ["failed", "blunder", "global_test", "dead_end", "uncontrolled", "accuracy", "prior_far", "weak_direction"]
_ACCURACY = re.compile(r"stationing accuracy ([\d.]+) mm worse than the required ([\d.]+) mm")


@dataclass
class Situation:
    """What the warnings are read from.

    ``scans`` in scan order, ``regs`` in the order of their (b, a) scans; ``pos``: scan id -> (x, y,
    source) on the plan, source 'adjusted' or 'prior'; ``nbrs``: the scans each scan shares an accepted or
    flagged registration with in the adjusted network; ``spacing``: the typical setup spacing (m);
    ``poses``/``priors``: scan id -> (stamp, T, C), C 6x6 in (x, y, z, roll, pitch, yaw); the prior is
    "far" when it is off the adjusted result by more than ``prior_far_m``/``prior_far_deg`` and 3 of its
    own sigma."""

    scans: list[ScanView]
    regs: list[RegView]
    pos: dict
    nbrs: dict[str, set[str]]
    spacing: float
    poses: dict
    priors: dict
    global_test: dict
    prior_far_m: float
    prior_far_deg: float
    #: the required stationing accuracy (mm): a doubt that moves no scan by more is a quiet note
    limit_mm: float = 10.0
    #: the scans placed by the adjustment, in scan order (candidates for "move closer to ...")
    placed: list[str] = field(init=False)
    #: the advised distance to the next setup, in words
    reach: str = field(init=False)

    def __post_init__(self):
        lo, hi = max(2, round(0.75 * self.spacing)), max(3, round(1.2 * self.spacing))
        self.reach = f"~{lo}-{hi} m"
        self.placed = [
            s.id for s in self.scans if s.id in self.pos and s.status in PLACED and self.pos[s.id][2] == "adjusted"
        ]

    def at(self, sid: str):
        """Where a scan is on the plan (x, y), or None."""
        return self.pos[sid][:2] if sid in self.pos else None

    def mid(self, g: RegView):
        """The middle of a registration's edge on the plan, or None."""
        if g.a in self.pos and g.b in self.pos:
            return (0.5 * (self.pos[g.a][0] + self.pos[g.b][0]), 0.5 * (self.pos[g.a][1] + self.pos[g.b][1]))
        return None


def warning(kind, level, subject, text, guidance="", at=None, details="", effect_mm=None) -> dict:
    """A warning (level 2 or 1) or a quiet note (level 0: worth knowing, nothing to do). ``details``: the
    statistics behind it (one tap away, never on the main view); ``effect_mm``: how far the scans would
    move if what it is about were wrong (external reliability), None where unknown."""
    return {
        "k": kind,
        "lvl": level,
        "s": subject,
        "t": text,
        "g": guidance,
        "at": None if at is None else [round(at[0], 3), round(at[1], 3)],
        "d": details[:600],
        "mm": None if effect_mm is None else round(float(effect_mm), 3),
    }


def mm_text(mm: float) -> str:
    """A length in mm as the crew reads it: '0.12 mm', '3.4 mm', '2.1 cm', '1.35 m'."""
    if mm >= 1000:
        return f"{mm / 1000:.2f} m"
    if mm >= 100:
        return f"{mm / 10:.0f} cm"
    if mm >= 20:
        return f"{mm / 10:.1f} cm"
    return f"{mm:.2g} mm" if mm < 1 else f"{mm:.1f} mm"


def _label(g: RegView) -> str:
    return f"registration {g.a} \u2192 {g.b}"


# ------------------------------------------------------------ scans
def failed(sit: Situation) -> list[dict]:
    """A scan that failed: move the setup closer to its nearest placed scan, or scan again."""
    out = []
    for s in sit.scans:
        if s.status != "failed":
            continue
        reason = s.reason or ""
        near = nearest(s.id, sit.pos, sit.placed)
        if "not registered" in reason and near:
            gd = (
                f"move the setup closer to {near} so the scans overlap more (within {sit.reach}), or add a "
                f"setup between them"
            )
        else:
            gd = "scan this setup again" + (f" (it should overlap {near})" if near else "")
        short = re.split(r";|\s\(", reason or "no reason given", maxsplit=1)[0][:140]
        out.append(warning("failed", 2, [s.id], f"{s.id} failed: {short}", gd, sit.at(s.id), reason))
    return out


def dead_ends(sit: Situation) -> tuple[list[dict], list[dict]]:
    """A scan held by a single registration, and where to put the next setup (the guides)."""
    out, guides = [], []
    for s in sit.scans:
        if not (s.status == "flagged" and "dead end" in (s.reason or "")):
            continue
        g = dead_end_guidance(s.id, sit.pos, sit.nbrs, sit.placed, sit.spacing, sit.reach)
        nb = sorted(sit.nbrs.get(s.id, ()))
        via = f" (only {nb[0]} connects it)" if len(nb) == 1 else ""
        out.append(
            warning(
                "dead_end",
                1,
                [s.id],
                f"{s.id} is a dead end: a single registration holds it{via}, so "
                "nothing checks its pose. Add a connecting scan or a control point.",
                g["t"] if g else "",
                sit.at(s.id),
            )
        )
        if g:
            guides.append(g)
    return out, guides


def accuracy(sit: Situation) -> list[dict]:
    """A scan whose stationing accuracy is worse than required."""
    out = []
    for s in sit.scans:
        reason = s.reason or ""
        if not (s.status == "flagged" and "stationing accuracy" in reason and "worse than" in reason):
            continue
        m = _ACCURACY.search(reason)
        txt = (
            f"{s.id}: stationing accuracy {m.group(1)} mm is worse than the required {m.group(2)} mm"
            if m
            else f"{s.id}: stationing accuracy worse than required"
        )
        out.append(
            warning(
                "accuracy",
                1,
                [s.id],
                txt,
                f"add a setup that overlaps {s.id} and a well-determined neighbour",
                sit.at(s.id),
            )
        )
    return out


def prior_far(sit: Situation) -> list[dict]:
    """A scan whose prior (sensors) was far from its adjusted pose."""
    out = []
    for s in sit.scans:
        pf = prior_far_text(s, sit.poses, sit.priors, sit.prior_far_m, sit.prior_far_deg)
        if pf:
            out.append(
                warning(
                    "prior_far",
                    1,
                    [s.id],
                    pf,
                    "check the compass away from steel, or enter the prior by hand if it keeps failing",
                    sit.at(s.id),
                )
            )
    return out


# ------------------------------------------------------------ registrations
def blunders(sit: Situation) -> list[dict]:
    """A registration the adjustment's data snooping removed, by its effect: how far the scans would
    move if it were put back (``effect_mm`` of the adjuster's record). Below the required stationing
    accuracy it is a quiet note; above it (or unknown) the crew is asked to check the two scans."""
    out = []
    for g in sit.regs:
        if g.status != "removed":
            continue
        mm = as_float(g.values.get("effect_mm"))
        who = g.values.get("effect_scan") or g.b
        details = "left out by data snooping: " + g.reason.replace("removed as a blunder by data snooping: ", "")
        if mm is not None and mm <= sit.limit_mm:
            out.append(
                warning(
                    "blunder",
                    0,
                    [g.a, g.b],
                    f"{_label(g)} disagreed a little with the other links and was left out; with it no scan "
                    f"would move more than {mm_text(mm)} (required {mm_text(sit.limit_mm)}): nothing to do",
                    "",
                    sit.mid(g),
                    details,
                    mm,
                )
            )
            continue
        moved = (
            f": with it, {who} would move {mm_text(mm)} (required {mm_text(sit.limit_mm)})" if mm is not None else ""
        )
        out.append(
            warning(
                "blunder",
                2,
                [g.a, g.b],
                f"{_label(g)} disagrees with the other links and was left out{moved}",
                f"check {g.a} and {g.b} (a person or an object moved?); rescan one of them if in doubt",
                sit.mid(g),
                details,
                mm,
            )
        )
    return out


def uncontrolled(sit: Situation) -> list[dict]:
    """A registration with partial redundancy below :data:`R_WEAK`: nothing else checks it."""
    out = []
    for g in sit.regs:
        if g.status not in ("accepted", "flagged"):
            continue
        r = g.redundancy
        if r is not None and r < R_WEAK:
            out.append(
                warning(
                    "uncontrolled",
                    1,
                    [g.a, g.b],
                    f"nothing checks {_label(g)}: an error in it would go unnoticed",
                    f"add a setup that overlaps both {g.a} and {g.b}",
                    sit.mid(g),
                    f"partial redundancy r = {r:.2f} < {R_WEAK}: no other measurement checks it",
                )
            )
    return out


def weak_directions(sit: Situation) -> list[dict]:
    """Each weak direction the ICP stage reported for a registration: a translation axis is rotated into
    the project frame with scan A's adjusted pose and named on the plan (or 'vertically')."""
    out = []
    for g in sit.regs:
        if g.status not in ("accepted", "flagged"):
            continue
        for k in sorted(x for x in g.icp if x.startswith("weak_direction_")):
            text = str(g.icp[k])
            axis = translation_axis(text)
            if axis is None:
                out.append(_weak_rotation(sit, g, text))
                continue
            pa = sit.poses.get(g.a)
            R = pa[1][:3, :3] if pa is not None else np.eye(3)
            ax = R @ axis
            where = "vertically" if abs(ax[2]) > 0.8 else f"along the {plan_axis(ax[0], ax[1])} axis of the plan"
            out.append(_weak_direction(sit, g, ax, where, text))
    return out


#: the lever arm (m) at which a scan's orientation uncertainty is read in mm: a typical target range
LEVER_M = 10.0


def _turn_mm(sit: Situation, sid: str) -> float | None:
    """The adjusted scan's orientation uncertainty (1 sigma, all three angles) as the shift it gives a point
    ``LEVER_M`` away (mm); None when the scan is not placed."""
    p = sit.poses.get(sid)
    if p is None or sid not in sit.placed:
        return None
    tr = float(np.trace(np.asarray(p[2], float)[3:, 3:]))
    return 1000.0 * LEVER_M * math.sqrt(tr) if math.isfinite(tr) and tr >= 0 else None


def _weak_rotation(sit: Situation, g: RegView, text: str) -> dict:
    """A rotation the ICP stage could not determine well, said with what holds the scans' orientation
    (their other links, the inclinometer and compass): the adjusted orientation uncertainty at 10 m."""
    label, mid = _label(g), sit.mid(g)
    m = AXIS.search(text)
    what = "the turn"
    if m:
        z = abs(float(m.group(4)))
        what = "the heading (turn about the vertical)" if z > 0.8 else "the tilt"
    mm = [x for x in (_turn_mm(sit, g.a), _turn_mm(sit, g.b)) if x is not None]
    worst = max(mm) if len(mm) == 2 else None
    details = f"ICP: {text[:300]}"
    if worst is not None and worst <= sit.limit_mm:
        return warning(
            "weak_direction",
            0,
            [g.a, g.b],
            f"{label} fixes {what} only weakly; the other links and the sensors hold both scans to "
            f"{mm_text(worst)} at {LEVER_M:.0f} m (required {mm_text(sit.limit_mm)})",
            "",
            mid,
            details,
            worst,
        )
    now = f"; at {LEVER_M:.0f} m the scans are known to {mm_text(worst)} only" if worst is not None else ""
    return warning(
        "weak_direction",
        1,
        [g.a, g.b],
        f"{label} fixes {what} only weakly: the scans see too little structure in common{now}",
        "add a setup with more structure in common with both",
        mid,
        details,
        worst,
    )


def _along(sit: Situation, sid: str, ax: np.ndarray) -> float | None:
    """The adjusted scan's 1-sigma position (mm) along the project-frame direction ``ax``; None unplaced."""
    p = sit.poses.get(sid)
    if p is None or sid not in sit.placed:
        return None
    C = np.asarray(p[2], float)[:3, :3]
    u = ax / max(np.linalg.norm(ax), 1e-12)
    v = float(u @ C @ u)
    return 1000.0 * math.sqrt(v) if math.isfinite(v) and v >= 0 else None


def _weak_direction(sit: Situation, g: RegView, ax: np.ndarray, where: str, text: str) -> dict:
    """A weak direction of a registration, said with what holds the two scans in it: the adjusted
    stationing accuracy along it. Within the required accuracy (the other links or the prior hold it) it
    is a quiet note; else a warning with the action."""
    label, mid = _label(g), sit.mid(g)
    sig = [x for x in (_along(sit, g.a, ax), _along(sit, g.b, ax)) if x is not None]
    worst = max(sig) if len(sig) == 2 else None
    held = "its other links hold" if len(sit.nbrs.get(g.b, ())) > 1 else "the prior (the scanner's sensors) holds"
    details = f"ICP: {text[:300]}"
    if worst is not None and worst <= sit.limit_mm:
        return warning(
            "weak_direction",
            0,
            [g.a, g.b],
            f"{label} sees little structure {where}; {held} both scans there to "
            f"{mm_text(worst)} (required {mm_text(sit.limit_mm)})",
            "",
            mid,
            details,
            worst,
        )
    now = f"; the scans are known there to {mm_text(worst)} only" if worst is not None else ""
    return warning(
        "weak_direction",
        1,
        [g.a, g.b],
        f"{label} is weak {where}: the scans see too little structure across it (a corridor?){now}",
        "add a setup that sees a cross wall, a door or a corner, or a target, from both",
        mid,
        details,
        worst,
    )


# ------------------------------------------------------------ the network
def global_test(sit: Situation) -> list[dict]:
    """The adjustment's global test in words: the scans fit together worse than their stated
    uncertainties say (a warning), or better (a note: the uncertainties look pessimistic by about
    sqrt(dof / value)). The statistic itself is in the details."""
    gt = sit.global_test
    if not (gt and gt.get("passed") is False):
        return []
    v, dof = as_float(gt.get("value")), as_float(gt.get("dof"))
    lo = as_float(gt.get("lower"))
    details = "global test: " + str(gt.get("text", ""))[:500]
    if v is not None and dof and lo is not None and v < lo:
        f = math.sqrt(dof / max(v, 1e-12))
        return [
            warning(
                "global_test",
                0,
                [],
                f"the links agree better than their stated uncertainties: those look pessimistic "
                f"(by about {f:.1f}×), so the stated accuracies are on the safe side",
                "",
                None,
                details,
            )
        ]
    f = f" (by about {math.sqrt(v / dof):.1f}×)" if v is not None and dof else ""
    return [
        warning(
            "global_test",
            2,
            [],
            f"the links disagree more than their stated uncertainties allow{f}",
            "look at the links left out and the flagged ones first",
            None,
            details,
        )
    ]


def crew_warnings(sit: Situation) -> tuple[list[dict], list[dict]]:
    """Every warning of the snapshot, listed by level, kind (:data:`KIND_ORDER`) and latest scan first,
    and the next-setup guides of the dead ends."""
    dead, guides = dead_ends(sit)
    W = failed(sit) + blunders(sit) + global_test(sit) + dead + uncontrolled(sit)
    W += accuracy(sit) + prior_far(sit) + weak_directions(sit)
    order = {k: i for i, k in enumerate(KIND_ORDER)}
    W.sort(key=lambda w: (-w["lvl"], order.get(w["k"], 99), -max([scan_order(x) for x in w["s"]] or [-1])))
    return W, guides


# ------------------------------------------------------------ helpers
def nearest(sid, pos, candidates, exclude=()):
    """The candidate nearest to ``sid`` on the plan (the last candidate if ``sid`` has no position)."""
    if sid not in pos:
        return candidates[-1] if candidates else None
    best, bd = None, math.inf
    for c in candidates:
        if c == sid or c in exclude or c not in pos:
            continue
        d = math.dist(pos[sid][:2], pos[c][:2])
        if d < bd:
            best, bd = c, d
    return best


def dead_end_guidance(sid, pos, nbrs, placed, spacing, reach):
    """Where to put the next setup near a dead-end scan: towards the nearest registered scan it is not
    connected to (closes a loop), or, if none is within reach, where it also sees its one neighbour."""
    if sid not in pos:
        return None
    nb = nbrs.get(sid, set())
    x = nearest(sid, pos, placed, exclude=nb)
    target, why = None, ""
    if x is not None and math.dist(pos[sid][:2], pos[x][:2]) <= 3.0 * spacing:
        target, why = x, f"so it overlaps both {sid} and {x} and closes a loop"
    else:
        n = nearest(sid, pos, sorted(nb))
        if n is not None:
            target, why = n, f"where it also sees {n}, so it registers to both and closes a loop"
    px, py = pos[sid][:2]
    if target is None:
        return {
            "scan": sid,
            "x": px,
            "y": py,
            "tx": px,
            "ty": py,
            "t": f"place the next setup within {reach} of {sid} so that it overlaps it",
        }
    tx, ty = pos[target][:2]
    d = math.hypot(tx - px, ty - py)
    if d < 1e-6:
        return None
    step = float(np.clip(0.5 * d, 0.5 * spacing, spacing))
    step = min(step, d) if target in nb else step
    gx, gy = px + (tx - px) / d * step, py + (ty - py) / d * step
    return {
        "scan": sid,
        "x": round(px, 3),
        "y": round(py, 3),
        "tx": round(gx, 3),
        "ty": round(gy, 3),
        "t": f"place the next setup within {reach} of {sid}, towards {target} ({plan_direction(tx - px, ty - py)} "
        f"on the plan, {target} is {d:.1f} m away), {why}",
    }


def _yaw(T: np.ndarray) -> float:
    return math.atan2(T[1, 0], T[0, 0])


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def prior_far_text(s: ScanView, poses: dict, priors: dict, far_m: float, far_deg: float) -> str:
    """The warning text when a placed scan's prior is far from its adjusted pose, else "".

    Far: the heading differs by more than max(``far_deg``, 3 sigma_yaw), or the plan position by more than
    max(``far_m``, 3 sigma_h) with sigma_h = sqrt((C_xx + C_yy) / 2) of the prior's covariance. Both poses
    must belong to the scan's current stamp."""
    p, q = poses.get(s.id), priors.get(s.id)
    if p is None or q is None or s.status not in PLACED:
        return ""
    if s.stamp_ns and (p[0] != s.stamp_ns or q[0] != s.stamp_ns):
        return ""
    T, Tp, Cp = p[1], q[1], q[2]
    d = float(np.hypot(*(Tp[:2, 3] - T[:2, 3])))
    dyaw = math.degrees(abs(_wrap(_yaw(Tp) - _yaw(T))))
    sig_h = math.sqrt(max(0.0, 0.5 * (Cp[0, 0] + Cp[1, 1]))) if np.all(np.isfinite(Cp)) else math.inf
    sig_yaw = math.degrees(math.sqrt(max(0.0, Cp[5, 5]))) if np.isfinite(Cp[5, 5]) else math.inf
    far_yaw = dyaw > max(far_deg, 3 * sig_yaw)
    far_pos = d > max(far_m, 3 * sig_h)
    if far_yaw:
        return (
            f"{s.id}: the prior heading was {dyaw:.0f}\u00b0 off the adjusted result "
            f"(prior 1-sigma {sig_yaw:.1f}\u00b0): compass disturbed?"
        )
    if far_pos:
        return (
            f"{s.id}: the prior position was {d:.2f} m from the adjusted result "
            f"(prior 1-sigma {sig_h:.2f} m): sensors disturbed or the scanner was carried unusually?"
        )
    return ""
