# An identification run (wmr-formation identify): the virtual leader drives the open-loop
# WMR model with chirps added to u_ad (core.leader.ExcitationWMRLeader), so the followers
# accelerate, brake and turn at every frequency from 0.05 to 1 Hz; the common (forward)
# and differential (turning) sweeps run in opposite directions.  The followers start on
# their formation positions.  Loaded after config/paper.yaml (+ corrections.yaml).
/**:
  ros__parameters:
    scenario_name: excitation
    scenario_duration: 30.0
    robots: [follower_1, follower_2]
/virtual_leader:
  ros__parameters:
    leader:
      type: excitation_wmr
      u_ad: [0.9, 1.0]                  # V, mean (right, left), Scenario 1's circle
      initial_pose: [0.0, 0.0, 0.0]
      excitation_amplitude: [0.8, 1.5]  # V, common and differential chirp amplitudes
      excitation_band: [0.02, 0.5]      # Hz
      excitation_period: 20.0           # s, one sweep
/plant_simulator:
  ros__parameters:
    initial_poses:
      follower_1: [-1.0606601717798212, 1.0606601717798212, 0.0]    # on its formation spot
      follower_2: [-1.0606601717798212, -1.0606601717798212, 0.0]
/follower_1/follower_controller:
  ros__parameters:
    formation:
      rho: 1.5
      theta: -0.7853981633974483   # -45 deg
/follower_2/follower_controller:
  ros__parameters:
    formation:
      rho: 1.5
      theta: 0.7853981633974483    # 45 deg
