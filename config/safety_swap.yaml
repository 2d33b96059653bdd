# Formation change that collides without the safety filter (issue #22): Scenario 1's team
# and leader, started in formation; at 10 s follower_1 (1.5 m, -45 deg) and follower_3
# (1.5 m, +45 deg) swap slots.  The quintic transition interpolates both angles through 0 deg
# at the same instant, so both slots meet at (1.5 m, 0 deg) half-way: without the filter the
# two robots drive into each other.  safety.min_distance 0.9 m: the paper's robot is 0.8 m
# wide between its wheels (b = 0.4 m).
#   wmr-formation simulate --scenario config/safety_swap.yaml --compare-safety --output results/swap
/**:
  ros__parameters:
    scenario_name: safety_swap
    scenario_duration: 40.0
    robots: [follower_1, follower_2, follower_3, follower_4]
    formation:
      transition_time: 6.0          # s, every change
    safety:
      enabled: true
      min_distance: 0.9             # m, centre to centre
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
    initial_poses:                  # the formation's slots at t = 0
      follower_1: [-1.0607, 1.0607, 0.0]
      follower_2: [-1.5, 2.5981, 0.0]
      follower_3: [-1.0607, -1.0607, 0.0]
      follower_4: [-1.5, -2.5981, 0.0]
/follower_1/follower_controller:
  ros__parameters:
    formation:
      rho: 1.5
      theta: -0.7853981633974483    # -45 deg
      changes:                      # s of leader time; m; rad
        time: [10.0]
        rho: [1.5]
        theta: [0.7853981633974483]     # -> +45 deg (follower_3's slot)
/follower_2/follower_controller:
  ros__parameters:
    formation: {rho: 3.0, theta: -1.0471975511965976}   # -60 deg
/follower_3/follower_controller:
  ros__parameters:
    formation:
      rho: 1.5
      theta: 0.7853981633974483     # +45 deg
      changes:
        time: [10.0]
        rho: [1.5]
        theta: [-0.7853981633974483]    # -> -45 deg (follower_1's slot)
/follower_4/follower_controller:
  ros__parameters:
    formation: {rho: 3.0, theta: 1.0471975511965976}    # +60 deg
