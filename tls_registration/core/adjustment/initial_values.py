"""Initial values of the unknowns for the first Gauss-Newton iteration.

Poses: a scan without a pose is chained through the registrations (``T_j = T_i T_ij``, breadth first) from
the nearest scan that has one; a component without any posed scan starts at the identity (at its GNSS
position if it has one) and is chained from there.  Targets: their known coordinates if they are control
points, else the first observation placed with its scan's pose; fixed control points always take their
known coordinates.
"""

from __future__ import annotations

from collections import defaultdict, deque

import numpy as np

from tls_registration.core.transforms import inv

__all__ = ["chain_poses", "initial_targets"]


def chain_poses(poses: dict, scans: list, active: list) -> None:
    """Give every scan in ``scans`` without an entry in ``poses`` an initial pose (in place)."""
    if all(k in poses for k in scans):
        return  # every scan has a pose: nothing to chain
    regs = [o for o in active if o.kind == "registration"]
    adj = defaultdict(list)
    for o in regs:
        adj[o.i].append((o.j, o.T))
        adj[o.j].append((o.i, None if o.T is None else inv(o.T)))
    gnss = {o.scan: o.p for o in active if o.kind == "gnss"}
    for start in scans:
        if start in poses:
            continue
        found = _nearest_posed(start, adj, poses)
        if found is None:
            T = np.eye(4)
            if start in gnss:
                T[:3, 3] = gnss[start]
            poses[start] = T
            found = start  # chain the component from here
        _chain_from(found, adj, poses)


def _nearest_posed(start, adj: dict, poses: dict):
    """The nearest scan with a pose through the registrations (breadth first), or None."""
    seen = {start: None}
    q = deque([start])
    while q:
        a = q.popleft()
        for b, _ in adj[a]:
            if b not in seen:
                seen[b] = a
                if b in poses:
                    return b
                q.append(b)
    return None


def _chain_from(root, adj: dict, poses: dict) -> None:
    q = deque([root])
    while q:
        a = q.popleft()
        for b, T_ab in adj[a]:
            if b not in poses:
                poses[b] = poses[a] @ T_ab
                q.append(b)


def initial_targets(targets: dict, poses: dict, active: list) -> tuple[dict, dict]:
    """Initial coordinates of the targets without any (in place); returns the active target observations
    by target and the active control coordinates by target."""
    tgt_obs = defaultdict(list)
    for o in active:
        if o.kind == "target":
            tgt_obs[o.target].append(o)
    ctrl = {o.target: o for o in active if o.kind == "control"}
    for c, lst in tgt_obs.items():
        if c not in targets:
            if c in ctrl and ctrl[c].frame is None:  # known coordinates in the site frame are not project ones
                targets[c] = ctrl[c].X.copy()
            else:
                o = lst[0]
                T = poses[o.scan]
                targets[c] = T[:3, :3] @ o.p + T[:3, 3]
    for c, o in ctrl.items():
        if o.fixed:
            targets[c] = o.X.copy()
    return tgt_obs, ctrl
