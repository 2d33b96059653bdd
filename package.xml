<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>wmr_formation_ros</name>
  <version>0.1.0</version>
  <description>
    Formation control of wheeled mobile robots (virtual leader, follower
    controllers, plant simulator) for ROS 2 Jazzy, with a ROS-free math core
    and offline reproduction tools.
  </description>
  <maintainer email="maintainer@example.com">wmr_formation_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- scipy and matplotlib are used by the offline tools (wmr-formation CLI). -->
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- numba is optional (extras "fast"): the compiled controller and plant kernel
       (core/kernel.py); without it the nodes run the numpy reference. -->
  <!-- cma (CMA-ES, `wmr-formation tune`) and dask distributed (`wmr-formation robustness
       --scheduler`) are used by the offline tools only; PyPI-only, "<name>-pip" keys. -->
  <exec_depend>python3-cma-pip</exec_depend>
  <exec_depend>python3-distributed-pip</exec_depend>
  <!-- rosbags (bag reading/writing without ROS) is not packaged for
       Debian/Ubuntu; the rosdep key follows the "<name>-pip" convention for
       PyPI-only packages. Here it is installed from requirements.txt. -->
  <exec_depend>python3-rosbags-pip</exec_depend>

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
