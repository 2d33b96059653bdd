"""Formation control of wheeled mobile robots for ROS 2 Jazzy."""
