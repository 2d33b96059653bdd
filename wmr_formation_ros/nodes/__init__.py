"""ROS 2 nodes (virtual leader, follower controller, plant simulator)."""
