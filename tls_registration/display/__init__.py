"""The field display: what a survey crew sees on a tablet while scanning.

``state`` is the ROS-free model of the published ``/tls/*`` topics (scans, statuses, registrations,
warnings in plain words, next-setup guidance, a decimated plan view of the map); ``server`` serves it
read-only over HTTP with server-sent events; ``nodes/display.py`` is the thin rclpy adapter.
"""
