"""ros2 launch tls_registration onboard.launch.py [params:=FILE] [output_dir:=DIR] [record:=true]

The same graph as `tls-registration run`: scan_ingest, prealignment, icp_registration, block_adjuster
(and mcap_recorder), each its own process, one params file for all. Where `ros2 launch` is not
available (PyPI wheels), use `tls-registration run`.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, SetEnvironmentVariable
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription


def generate_launch_description():
    share = get_package_share_directory("tls_registration")
    params = LaunchConfiguration("params")
    output_dir = LaunchConfiguration("output_dir")
    nodes = [
        Node(package="tls_registration", executable=name, name=name, output="screen", parameters=[params])
        for name in ("scan_ingest", "prealignment", "icp_registration")
    ]
    nodes.append(
        Node(
            package="tls_registration",
            executable="block_adjuster",
            name="block_adjuster",
            output="screen",
            parameters=[params, {"output_dir": output_dir}],
        )
    )
    nodes.append(
        Node(
            package="tls_registration",
            executable="mcap_recorder",
            name="mcap_recorder",
            output="screen",
            parameters=[{"output": [output_dir, "/session.mcap"]}],
            condition=IfCondition(LaunchConfiguration("record")),
        )
    )
    return LaunchDescription(
        [
            DeclareLaunchArgument("params", default_value=os.path.join(share, "config", "small_interior.yaml")),
            DeclareLaunchArgument("output_dir", default_value="tls_session"),
            DeclareLaunchArgument("record", default_value="true"),
            # keep DDS discovery on this host unless the caller chose otherwise (a scanner on the subnet)
            SetEnvironmentVariable(
                "ROS_AUTOMATIC_DISCOVERY_RANGE", os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
            ),
            *nodes,
        ]
    )
