# Formation change that collides without the safety filter (issue #22): a column folding into
# a wedge.  Scenario 1's team and leader start in single file behind the leader, in the order
# follower_2, follower_1, follower_4, follower_3 (1.5, 3, 4.5, 6 m); at 10 s the column folds
# into Scenario 1's wedge.  The head of the column drops back to an outer slot while the robot
# behind it moves up to the inner slot on the same side: half-way both pairs are 0.3-0.5 m apart.
#   wmr-formation simulate --scenario config/safety_fold.yaml --compare-safety --output results/fold
/**:
  ros__parameters:
    scenario_name: safety_fold
    scenario_duration: 40.0
    robots: [follower_1, follower_2, follower_3, follower_4]
    formation:
      transition_time: 6.0          # s, every change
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
    initial_poses:                  # the column's slots at t = 0
      follower_2: [-1.5, 0.0, 0.0]
      follower_1: [-3.0, 0.0, 0.0]
      follower_4: [-4.5, 0.0, 0.0]
      follower_3: [-6.0, 0.0, 0.0]
/follower_1/follower_controller:
  ros__parameters:
    formation:
      rho: 3.0
      theta: 0.0
      changes: {time: [10.0], rho: [1.5], theta: [-0.7853981633974483]}    # -> (1.5 m, -45 deg)
/follower_2/follower_controller:
  ros__parameters:
    formation:
      rho: 1.5
      theta: 0.0
      changes: {time: [10.0], rho: [3.0], theta: [-1.0471975511965976]}    # -> (3 m, -60 deg)
/follower_3/follower_controller:
  ros__parameters:
    formation:
      rho: 6.0
      theta: 0.0
      changes: {time: [10.0], rho: [1.5], theta: [0.7853981633974483]}     # -> (1.5 m, +45 deg)
/follower_4/follower_controller:
  ros__parameters:
    formation:
      rho: 4.5
      theta: 0.0
      changes: {time: [10.0], rho: [3.0], theta: [1.0471975511965976]}     # -> (3 m, +60 deg)
