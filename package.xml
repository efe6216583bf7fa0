<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tls_registration</name>
  <version>0.1.0</version>
  <description>Onboard registration of terrestrial laser scans during acquisition: scan ingest, prealignment,
    ICP, block adjustment with geodetic quality measures, MCAP logging and replay, export to E57, LAS/LAZ,
    PTX and pose files, georeferencing in an EPSG CRS.</description>
  <maintainer email="tls-registration@example.invalid">tls_registration developers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_python</buildtool_depend>

  <!-- ROS packages the nodes import or whose messages they send (io/messages.py, nodes/common.py TOPICS) -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <!-- /tf_static (tf2_msgs/TFMessage): published live where it is installed (nodes/adjuster.py) -->
  <exec_depend>tf2_msgs</exec_depend>
  <!-- launch/onboard.launch.py and the share-directory lookup of the default params -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>rmw_fastrtps_cpp</exec_depend>

  <!-- Python libraries with rosdep keys (Debian/Ubuntu packages); see README "Dependencies and why" -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-pyproj</exec_depend>
  <!-- Python libraries without a Debian package (no rosdep key to name): install them with
       `pip install -r requirements.txt`: kiss-icp, filterpy, mcap, mcap-ros2-support, rosbags, pye57,
       laspy, lazrs, starlette, uvicorn, dask[distributed] -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
