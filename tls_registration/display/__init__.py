"""The field display: what a survey crew sees on a tablet while scanning.

``state`` is the ROS-free model of the published ``/tls/*`` topics and the snapshot it builds; it
holds ``network`` views (scans, statuses, registrations), reads ``warnings`` in plain words with
next-setup guidance, and draws with ``plan`` (directions, ellipses, a decimated plan view of the map);
``server`` serves it read-only over HTTP with server-sent events; ``nodes/display.py`` is the thin
rclpy adapter.
"""
