"""Data snooping (Baarda): remove the worst blunder, one whole observation at a time, while a normalised
residual exceeds the critical value ``w_crit = sqrt(chi2_1(1 - alpha0))``, re-adjusting after each removal.

The observation with the largest ``|w|`` is the candidate.  Observations within 1 % of its ``|w|`` are its
competitors: the test cannot tell them apart (two observations in series, e.g. a registration and the
inclination of the scan it alone holds), so the removal is recorded as not identifiable and re-tested once
a newer observation shares a scan with it (:func:`retest_unlocated`).  Between a registration and a sensor
observation (inclination, heading, GNSS, control) that are not separable:

* bridge: the registration is the only one placing its scan (its translation components have no
  redundancy, r < ``r_test_min``): the sensor observation is removed, not the registration, which would
  detach the scan and everything registered through it;
* else the registration is removed (it can be registered again; a sensor observation cannot be re-derived)
  and the sensor observation kept.

Cut edge: a registration without translation redundancy whose largest component is over the critical value
but whose whole observation passes its own test (``T = v^T Q_vv^+ v / s0^2`` against ``chi2(rank)``,
alpha0) is kept and reported: what it shows is not locatable on it, and removing it would detach every scan
beyond it.  A cut edge that fails its group test too is removed as any blunder.

Every decision is a record with its evidence: ``w`` with its threshold, the residual, the partial
redundancy, the group test, the competitors and the rule applied.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .quality import AdjustmentResult, ObservationResult

__all__ = ["restored_records", "retest_unlocated", "snoop"]


def retest_unlocated(rejected: dict, obs: dict, seq: dict) -> list[str]:
    """A removal data snooping could not locate (a competitor with the same |w|: two observations in
    series) is re-tested once a newer observation shares a scan with it: with that redundancy the test may
    now tell which of the two was wrong.  Takes such removals out of ``rejected`` and returns their ids.
    ``seq``: id -> the order in which the observation was added."""
    out = []
    for oid, ev in list(rejected.items()):
        if (ev.get("identifiable") or {}).get("value", True) or oid not in obs:
            continue
        sc = set(obs[oid].scans)
        if any(
            seq.get(o.id, 0) > ev.get("n_observations", 0) and sc & set(o.scans) for o in obs.values() if o.id != oid
        ):
            del rejected[oid]
            out.append(oid)
    return out


def restored_records(retested: list, rejected: dict, obs: dict) -> list:
    """One record per re-tested removal that the new solve no longer rejects."""
    return [
        {
            "id": oid,
            "kind": obs[oid].kind,
            "scans": list(obs[oid].scans),
            "action": "restored",
            "rule": "removed before without being locatable; re-tested "
            "with the newer observations of its scans and no longer rejected",
        }
        for oid in retested
        if oid not in rejected
    ]


def _w_max(o: ObservationResult) -> float:
    return float(np.nanmax(np.abs(o.w)))


def _worst_component(o: ObservationResult) -> int:
    return int(np.nanargmax(np.abs(o.w)))


def _largest_w(res: AdjustmentResult, kept: set, crit: float):
    """The observation with the largest |w| above ``crit`` (not among ``kept``), that |w| and its component;
    (None, crit, None) when there is none."""
    worst, wmax, comp = None, crit, None
    for o in res.observations.values():
        if o.id in kept:
            continue
        if o.w.size and np.isfinite(o.w).any():
            k = _worst_component(o)
            if abs(o.w[k]) > wmax:
                worst, wmax, comp = o, abs(o.w[k]), k
    return worst, wmax, comp


@dataclass
class _Removal:
    obs: ObservationResult  # the observation removed
    comp: int  # its component with the largest |w|
    competitors: list  # observations the test cannot separate from it
    instead_of: ObservationResult | None  # the candidate it is removed instead of
    bridge: bool  # removed because the registration is the only link of its scan


def _decide(worst: ObservationResult, comp: int, comp_obs: list, crit: float, r_test_min: float) -> _Removal | None:
    """Which observation goes for the candidate ``worst`` (module docstring); None: it is a cut edge that
    passes its group test and is kept."""
    regs = sorted(
        (o for o in comp_obs if o.kind == "registration" and set(o.scans) & set(worst.scans) and _w_max(o) > crit),
        key=lambda o: (-_w_max(o), str(o.id)),
    )
    sensors = [o for o in comp_obs if o.kind != "registration" and set(o.scans) & set(worst.scans)]
    reg = worst if worst.kind == "registration" else (regs[0] if regs else None)
    other = (sensors[0] if sensors else None) if worst.kind == "registration" else worst
    if reg is not None and other is not None and bool(np.all(np.asarray(reg.r[:3]) < r_test_min)):
        return _Removal(
            other,
            _worst_component(other),
            [reg] + [o for o in comp_obs if o is not other and o is not reg],
            reg if worst is reg else None,
            True,
        )
    if (
        worst.kind == "registration"
        and bool(np.all(np.asarray(worst.r[:3]) < r_test_min))
        and worst.group_test.get("threshold") is not None
        and worst.group_test["value"] <= worst.group_test["threshold"]
    ):
        return None
    if worst.kind != "registration" and regs:
        return _Removal(
            regs[0], _worst_component(regs[0]), [worst] + [o for o in comp_obs if o is not regs[0]], worst, False
        )
    return _Removal(worst, comp, comp_obs, None, False)


def _kept_record(o: ObservationResult, comp: int, crit: float) -> dict:
    gt = o.group_test
    return {
        "id": o.id,
        "kind": o.kind,
        "scans": list(o.scans),
        "action": "kept",
        "w": {
            "value": float(o.w[comp]),
            "component": o.components[comp],
            "threshold": crit,
            "method": "normalised residual w = v / (s0 sqrt(qvv))",
        },
        "group_test": gt,
        "rule": (
            f"the only registration placing the scans beyond it (translation redundancy 0) "
            f"and its whole observation passes its test (T = {gt['value']:.1f} <= "
            f"{gt['threshold']:.1f}, {gt['dof']} dof): kept, check it"
        ),
    }


def _removal_record(
    d: _Removal, n_removal: int, crit: float, alpha0: float, variance_factor: float, n_observations: int
) -> dict:
    o, comp = d.obs, d.comp
    ev = {
        "id": o.id,
        "kind": o.kind,
        "scans": list(o.scans),
        "removal": n_removal,
        "w": {
            "value": float(o.w[comp]),
            "component": o.components[comp],
            "method": "normalised residual w = v / (s0 sqrt(qvv)), largest |w| of all "
            "observations (Baarda data snooping, one removal per step)",
            "threshold": crit,
            "alpha0": alpha0,
        },
        "residual": {
            "value": float(o.v[comp]),
            "component": o.components[comp],
            "all": {c: float(x) for c, x in zip(o.components, o.v)},
        },
        "partial_redundancy": float(o.r[comp]),
        "group_test": o.group_test,
        "variance_factor_before": variance_factor,
    }
    comp_ids = [c.id for c in d.competitors]
    ev["n_observations"] = n_observations
    ev["identifiable"] = {
        "value": not comp_ids,
        "competitors": comp_ids,
        "method": "another observation with |w| >= 0.99 max|w| (e.g. two registrations in series "
        "at a scan with only two connections) makes the blunder not locatable",
    }
    if d.bridge:
        ev["rule"] = (
            f"not separable from {d.competitors[0].id}, which is the only registration placing its "
            f"scan (translation redundancy 0): the {o.kind} is removed rather than detach "
            "the scan; re-tested when the scan gets another observation"
        )
    if d.instead_of is not None:
        alt = d.instead_of
        k = _worst_component(alt)
        ev["instead_of"] = {
            "id": alt.id,
            "kind": alt.kind,
            "w": float(alt.w[k]),
            "component": alt.components[k],
            "rule": ev["rule"]
            if d.bridge
            else f"the {alt.kind} observation had the largest |w| but the registration's "
            "is within 1 % of it (not separable): the registration is removed (it can be "
            f"registered again) and the {alt.kind} kept",
        }
    return ev


def snoop(
    res: AdjustmentResult,
    solve_once: Callable[..., AdjustmentResult],
    rejected: dict,
    *,
    crit: float,
    alpha0: float,
    r_test_min: float,
    n_observations: int,
    max_removals: int | None = None,
) -> tuple[AdjustmentResult, list]:
    """Data snooping from the solve ``res``: each removal goes into ``rejected`` (id -> its record, which
    ``solve_once`` leaves out) and is followed by a new solve.  Returns the last solve and the records of
    every removal and every kept cut edge, in order."""
    log = []
    n_rem = 0
    kept: set = set()  # registrations over the critical value that are kept (the cut-edge rule)
    while max_removals is None or n_rem < max_removals:
        worst, wmax, comp = _largest_w(res, kept, crit)
        if worst is None or res.redundancy["n_minus_u"] <= 0:
            break
        comp_obs = [
            o
            for o in res.observations.values()
            if o is not worst and o.w.size and np.isfinite(o.w).any() and np.nanmax(np.abs(o.w)) >= 0.99 * wmax
        ]
        d = _decide(worst, comp, comp_obs, crit, r_test_min)
        if d is None:
            kept.add(worst.id)
            log.append(_kept_record(worst, comp, crit))
            continue
        ev = _removal_record(d, n_rem + 1, crit, alpha0, res.variance_factor["value"], n_observations)
        rejected[d.obs.id] = ev
        try:
            new = solve_once(None, compute_quality=True)
        except np.linalg.LinAlgError:
            # without it the network is no longer determined (e.g. two parts of a block left tied by one
            # point, free to turn about it): it stays, said so, and the solve with it is restored
            del rejected[d.obs.id]
            kept.update((d.obs.id, worst.id))
            log.append(
                _kept_record(d.obs, _worst_component(d.obs), crit)
                | {"rule": "its removal leaves the network undetermined (singular normal matrix): kept, check it"}
            )
            res = solve_once(None, compute_quality=True)
            continue
        log.append(ev)
        n_rem += 1
        res = new
    return res, log
