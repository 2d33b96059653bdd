# Scenario 2 (Section 4.1): the analytic trajectory (59).
# Loaded after config/paper.yaml (and config/corrections.yaml for the default).
# Angles in rad; the comments give degrees.
/**:
  ros__parameters:
    scenario_name: scenario_2
    scenario_duration: 125.66370614359172   # s, T_f = 2 pi / omega_0 (docs/paper_notes.md)
    robots: [follower_1, follower_2, follower_3, follower_4]
/virtual_leader:
  ros__parameters:
    leader:
      type: epitrochoid               # eq. (59)
      center: [2.5, 0.0]              # m, (x_g, y_g)
      radii: [6.0, 1.0]               # m, (R_0, R_1)
      omega: 0.05                     # rad/s, omega_0
      harmonic: 4.0                   # the 4 omega_0 t term
/plant_simulator:
  ros__parameters:
    initial_poses:
      follower_1: [8.0, 0.0, 1.5707963267948966]   # phi = pi/2
      follower_2: [7.0, -1.0, 1.5707963267948966]   # phi = pi/2
      follower_3: [11.0, 0.0, 1.5707963267948966]   # phi = pi/2
      follower_4: [12.0, -1.0, 1.5707963267948966]   # phi = pi/2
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
