"""tls_registration: onboard registration of terrestrial laser scans over ROS 2."""

__version__ = "0.1.0"
