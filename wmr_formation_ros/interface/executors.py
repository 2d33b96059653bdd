"""
Which rclpy executor the nodes spin (ROS-free): the environment variable and its values.

Read by :func:`wmr_formation_ros.ros.runtime.executor_kind` in every node, set by the
bringup (:func:`wmr_formation_ros.bringup.processes.child_env`, ``run --executor``).
"""

EXECUTOR_ENV = 'WMR_FORMATION_EXECUTOR'
EXECUTORS = ('events', 'single')   # rclpy.experimental.EventsExecutor | SingleThreadedExecutor
