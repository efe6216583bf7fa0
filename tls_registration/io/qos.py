"""The QoS of the topic contract, without rclpy: what each publisher offers, and its record in an MCAP
channel's ``offered_qos_profiles`` metadata the way rosbag2 (metadata version 9, Jazzy and later) writes it
(a YAML list, one entry per publisher; policies by name), so that a replay (``ros2 bag play``, rosbags,
our bag_player) offers latched topics as transient local again.

The nodes build their rclpy QoSProfiles from these specs (nodes/common.py), the offline command records
them for the topics it writes (io/bags.py ``BagWriter``), the recorder records what the publishers it
finds actually offer.
"""

from __future__ import annotations

from dataclasses import dataclass

import yaml


@dataclass(frozen=True)
class QosSpec:
    """One publisher's QoS: history keep_last with ``depth``, reliability, durability (rosbag2 names)."""

    depth: int
    reliability: str = "reliable"  # reliable | best_effort
    durability: str = "volatile"  # volatile | transient_local
    history: str = "keep_last"  # keep_last | keep_all

    def as_dict(self) -> dict:
        """rosbag2's YAML entry; deadline, lifespan and lease 0 = the RMW default (infinite)."""
        zero = {"sec": 0, "nsec": 0}
        return {
            "history": self.history,
            "depth": int(self.depth),
            "reliability": self.reliability,
            "durability": self.durability,
            "deadline": dict(zero),
            "lifespan": dict(zero),
            "liveliness": "automatic",
            "liveliness_lease_duration": dict(zero),
            "avoid_ros_namespace_conventions": False,
        }


def events(depth: int = 100) -> QosSpec:
    """Reliable, volatile: streams where every message matters (scans, priors, registrations)."""
    return QosSpec(depth)


def latched(depth: int = 1) -> QosSpec:
    """Reliable, transient local: state a late subscriber needs at once (map, poses, markers, TF)."""
    return QosSpec(depth, durability="transient_local")


#: how many /tls/scan_poses messages the adjuster keeps for late joiners (one batch = one per scan)
SCAN_POSES_KEPT = 5000
#: how many /tls/targets messages (one per scan) the ingest node keeps for late joiners
TARGETS_KEPT = 1000
#: the block adjuster keeps the last outputs.snapshot_every markers / status messages (the default)
SNAPSHOTS_KEPT = 10
#: what the stages keep (latched) for a node that (re)joins the running graph (docs/ARCHITECTURE.md
#: "Supervision"): the reduced scans (one per scan; the largest messages: the ingest node holds them, as a
#: map server holds its map), the priors and registrations (small, one or a few per scan) and the status
#: messages of the ingest, prealignment and ICP stages (a few per scan)
SCANS_KEPT = 500
EVENTS_KEPT = 5000
STATUS_KEPT = 5000

#: the publishers' QoS of each output topic of the graph (the status topic has four publishers)
TOPIC_QOS: dict[str, list[QosSpec]] = {
    "/tls/scans": [latched(SCANS_KEPT)],
    "/tls/targets": [latched(TARGETS_KEPT)],
    "/tls/prealignment": [latched(EVENTS_KEPT)],
    "/tls/prealignment/relative": [latched(EVENTS_KEPT)],
    "/tls/registrations": [latched(EVENTS_KEPT)],
    "/tls/scan_poses": [latched(SCAN_POSES_KEPT)],
    "/tls/network/relative_poses": [latched(SCAN_POSES_KEPT)],
    "/tls/poses": [latched()],
    "/tls/map": [latched()],
    "/tls/network/markers": [latched(SNAPSHOTS_KEPT)],
    # ingest, prealignment, ICP, block adjuster (and the launcher's supervision events, depth 100)
    "/tls/network/status": [
        latched(STATUS_KEPT),
        latched(STATUS_KEPT),
        latched(STATUS_KEPT),
        latched(SNAPSHOTS_KEPT),
    ],
    # tf2_ros StaticTransformBroadcaster: reliable, transient local, depth 1 (each message the full set)
    "/tf_static": [latched()],
}


def qos_metadata(specs: list[QosSpec] | None) -> str:
    """The ``offered_qos_profiles`` string of an MCAP channel ('' when unknown, as rosbag2 leaves it)."""
    if not specs:
        return ""
    return yaml.safe_dump([s.as_dict() for s in specs], default_flow_style=False, sort_keys=False).strip()


def recorded_qos(bag) -> dict[str, list[QosSpec]]:
    """topic -> the publishers' QoS recorded in a bag (MCAP channel metadata or a rosbag2 folder's
    metadata.yaml, read by rosbags); topics recorded without QoS are absent, an unreadable bag gives {}."""
    from pathlib import Path

    from rosbags.highlevel import AnyReader

    out: dict[str, list[QosSpec]] = {}
    try:
        with AnyReader([Path(bag)]) as r:
            for c in r.connections:
                profiles = getattr(c.ext, "offered_qos_profiles", None) or []
                specs = [
                    QosSpec(
                        depth=int(q.depth),
                        reliability=q.reliability.name.lower(),
                        durability=q.durability.name.lower(),
                        history=q.history.name.lower(),
                    )
                    for q in profiles
                ]
                if specs:
                    out.setdefault(c.topic, []).extend(specs)
    except Exception:
        return {}
    return out
