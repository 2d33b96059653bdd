# A larger team: 8 followers behind a figure-eight virtual leader (lemniscate of Gerono).
# Loaded after config/paper.yaml and config/corrections.yaml like the paper's scenarios.
# Initial poses: each robot 1 m behind (along -x) its formation slot at t = 0, heading pi/4.
/**:
  ros__parameters:
    scenario_name: team_8_figure_eight
    scenario_duration: 120.0   # s
    robots: [follower_1, follower_2, follower_3, follower_4, follower_5, follower_6, follower_7, follower_8]
/virtual_leader:
  ros__parameters:
    leader:
      type: figure_eight
      center: [0.0, 0.0]   # m
      amplitude: 15.0      # m, x half-width
      omega: 0.03          # rad/s (one loop in 209 s, peak speed 0.64 m/s)
/plant_simulator:
  ros__parameters:
    initial_poses:
      follower_1: [-2.500, -0.000, 0.7853981633974483]
      follower_2: [-1.000, -1.500, 0.7853981633974483]
      follower_3: [-3.898, 0.776, 0.7853981633974483]
      follower_4: [-0.224, -2.898, 0.7853981633974483]
      follower_5: [-5.347, -1.165, 0.7853981633974483]
      follower_6: [-2.165, -4.347, 0.7853981633974483]
      follower_7: [-7.000, -0.000, 0.7853981633974483]
      follower_8: [-1.000, -6.000, 0.7853981633974483]
/follower_1/follower_controller:
  ros__parameters:
    formation:
      rho: 1.5
      theta: -0.7853981633974483   # -45 deg
/follower_2/follower_controller:
  ros__parameters:
    formation:
      rho: 1.5
      theta: 0.7853981633974483   # 45 deg
/follower_3/follower_controller:
  ros__parameters:
    formation:
      rho: 3.0
      theta: -1.0471975511965976   # -60 deg
/follower_4/follower_controller:
  ros__parameters:
    formation:
      rho: 3.0
      theta: 1.0471975511965976   # 60 deg
/follower_5/follower_controller:
  ros__parameters:
    formation:
      rho: 4.5
      theta: -0.5235987755982988   # -30 deg
/follower_6/follower_controller:
  ros__parameters:
    formation:
      rho: 4.5
      theta: 0.5235987755982988   # 30 deg
/follower_7/follower_controller:
  ros__parameters:
    formation:
      rho: 6.0
      theta: -0.7853981633974483   # -45 deg
/follower_8/follower_controller:
  ros__parameters:
    formation:
      rho: 6.0
      theta: 0.7853981633974483   # 45 deg
