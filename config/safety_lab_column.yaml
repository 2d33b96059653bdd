# The formation of the safety filter's lab study (config/robustness_safety.yaml, issue #22):
# config/lab_example.yaml's team in a column behind its figure-eight leader, 0.6 m apart.
# Its own V (0.7-1.0 m, +-20/60 deg) is not reachable with safety.min_distance 0.4 m: each slot
# turns with its follower's heading, and in the figure-eight's turns two slots pass 0.30 m apart
# (the team_guard note of lab_example.yaml); a V of 0.8-1.8 m even crosses (0.00-0.16 m).  The
# column keeps >= 0.89 m between the robots over the whole figure eight (simulated, no filter).
/robot_1/follower_controller:
  ros__parameters:
    formation: {rho: 0.6, theta: 0.0}
/robot_2/follower_controller:
  ros__parameters:
    formation: {rho: 1.2, theta: 0.0}
/robot_3/follower_controller:
  ros__parameters:
    formation: {rho: 1.8, theta: 0.0}
/robot_4/follower_controller:
  ros__parameters:
    formation: {rho: 2.4, theta: 0.0}
/plant_simulator:
  ros__parameters:
    initial_poses:                  # behind the leader's start (0, 0, 45 deg), in the arena
      robot_1: [-0.42, -0.42, 0.785]
      robot_2: [-0.85, -0.85, 0.785]
      robot_3: [-1.27, -1.27, 0.785]
      robot_4: [-1.75, -1.40, 0.785]
