# Scenario 3 (Section 4.1): very large initial errors; the leader is Scenario 1's (see docs/paper_notes.md).
# Loaded after config/paper.yaml (and config/corrections.yaml for the default).
# Angles in rad; the comments give degrees.
/**:
  ros__parameters:
    scenario_name: scenario_3
    scenario_duration: 125.66370614359172   # s, T_f = 2 pi / omega_0 (docs/paper_notes.md)
    robots: [follower_1, follower_2, follower_3, follower_4]
/virtual_leader:
  ros__parameters:
    leader:
      type: open_loop_wmr             # the WMR model (1), (6) driven by constant voltages
      u_ad: [0.9, 1.0]                # V, (right, left)
      initial_pose: [0.0, 0.0, 0.0]   # p_d(0) = (0 m, 0 m, 0 rad)
/plant_simulator:
  ros__parameters:
    initial_poses:
      follower_1: [-40.0, 20.0, 0.0]
      follower_2: [-50.0, 10.0, 0.0]
      follower_3: [-40.0, -20.0, 0.0]
      follower_4: [-50.0, -10.0, 0.0]
/follower_1/follower_controller:
  ros__parameters:
    formation:
      rho: 1.5
      theta: -0.7853981633974483   # -45 deg
/follower_2/follower_controller:
  ros__parameters:
    formation:
      rho: 3.0
      theta: -1.0471975511965976   # -60 deg
/follower_3/follower_controller:
  ros__parameters:
    formation:
      rho: 1.5
      theta: 0.7853981633974483   # 45 deg
/follower_4/follower_controller:
  ros__parameters:
    formation:
      rho: 3.0
      theta: 1.0471975511965976   # 60 deg
