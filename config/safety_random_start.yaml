# A start that collides without the safety filter (issue #22): Scenario 1's team, wedge and
# leader, the robots starting where they happen to stand (positions uniform in an 8 x 8 m square
# around the leader's start, at least 1.5 m apart, headings uniform: numpy default_rng(1)).
# On their way to their slots follower_2 and follower_3 cross: 3 mm apart without the filter.
#   wmr-formation simulate --scenario config/safety_random_start.yaml --compare-safety \
#       --output results/random_start
/**:
  ros__parameters:
    scenario_name: safety_random_start
    scenario_duration: 30.0
    robots: [follower_1, follower_2, follower_3, follower_4]
    safety:
      enabled: true
      min_distance: 0.9             # m, centre to centre (the robot is 0.8 m between its wheels)
      lookahead: 0.1                # m
      rate: 8.0                     # 1/s and the right-hand tie-break: tuned on the study
      sidestep: 6.0                 # (docs/robustness/safety.md)
/virtual_leader:
  ros__parameters:
    leader:
      type: open_loop_wmr
      u_ad: [0.9, 1.0]
      initial_pose: [0.0, 0.0, 0.0]
/plant_simulator:
  ros__parameters:
    initial_poses:
      follower_1: [-3.93, 2.0, 2.9]
      follower_2: [-1.78, -1.76, 1.41]
      follower_3: [-3.37, -0.12, 0.26]
      follower_4: [-2.9, 3.85, -1.4]
/follower_1/follower_controller:
  ros__parameters:
    formation: {rho: 1.5, theta: -0.7853981633974483}   # -45 deg
/follower_2/follower_controller:
  ros__parameters:
    formation: {rho: 3.0, theta: -1.0471975511965976}   # -60 deg
/follower_3/follower_controller:
  ros__parameters:
    formation: {rho: 1.5, theta: 0.7853981633974483}    # +45 deg
/follower_4/follower_controller:
  ros__parameters:
    formation: {rho: 3.0, theta: 1.0471975511965976}    # +60 deg
