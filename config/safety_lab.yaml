# The lab of the safety filter's study (config/robustness_safety.yaml, issue #22): the robots,
# motion capture and figure-eight leader of config/lab_example.yaml in a 7 x 6 m room, the four
# robots in a column 0.6 m apart behind the leader.  lab_example's own V (0.7-1.0 m, +-20/60 deg)
# cannot keep 0.4 m: each slot turns with its follower's heading, and in the figure-eight's
# turns two of its slots pass 0.30 m apart (simulated without any filter; a V of 0.8-1.8 m even
# crosses); compact formations that fit the 4 x 3 m arena pass 0.20-0.30 m apart.  The column
# keeps 0.60 m but trails up to 2.6 m from the centre (its slots, as core.lab checks them, 3 m), hence the larger
# room.
#   wmr-formation simulate --scenario config/safety_lab.yaml --output results/safety_lab
/**:
  ros__parameters:
    lab_file_version: 1
    scenario_name: safety_lab
    scenario_duration: 60.0     # s (run length of simulations; --duration overrides)
    robots: [robot_1, robot_2, robot_3, robot_4]
    world_frame: world          # frame_id of the motion-capture poses
    control_period: 0.02        # s (50 Hz; poses should arrive at least this often)
    voltage_limit: 12.0         # V per wheel: the motors' rated voltage
    arena:
      x: [-3.5, 3.5]            # m, world frame: a 7 x 6 m room
      y: [-3.0, 3.0]
    robot:                      # shared by all four robots (a robot's own section may override)
      b: 0.165                  # m, half the track (track 0.33 m)
      d: 0.05                   # m, centre of mass ahead of the axle midpoint
      m_c: 8.0                  # kg, platform with battery, without wheels and rotors
      m_w: 0.5                  # kg, one wheel plus its motor's rotor
      I_c: 0.2                  # kg m^2, platform yaw inertia (0.45 x 0.38 m box, 8 kg)
      I_m: 0.001                # kg m^2, wheel + rotor about a wheel diameter
      r: 0.0975                 # m, wheel radius (195 mm wheels)
      n: 38.3                   # gear ratio
      R_a: 1.2                  # ohm, armature resistance
      L_a: 0.0005               # H (neglected by the model, eq. (4))
      K_b: 0.0229               # V s/rad, back-EMF constant
      K_tau: 0.0229             # N m/A, torque constant (= K_b in SI units)
    plant:                      # what a simulator of these robots uses (not the controllers)
      friction_viscous: 0.15    # eq. (57), scaled from the paper's robot by mass and wheel radius
      friction_coulomb: 0.2
      disturbance_amplitude: 0.0   # no synthetic disturbance (58) on a lab robot
    sensor:                     # motion capture
      position_noise_std: 0.001   # m
      heading_noise_std: 0.003    # rad
/virtual_leader:
  ros__parameters:
    leader:
      type: figure_eight        # lemniscate of Gerono: x = A sin(w t), y = (A/2) sin(2 w t)
      center: [0.0, 0.0]        # m
      amplitude: 0.8            # m: a 1.6 x 0.8 m figure eight
      omega: 0.3                # rad/s: one loop in 21 s, peak speed 0.34 m/s
/robot_1/follower_controller:
  ros__parameters:
    formation: {rho: 0.6, theta: 0.0}     # a column behind the leader, 0.6 m apart
/robot_2/follower_controller:
  ros__parameters:
    formation: {rho: 1.2, theta: 0.0}
/robot_3/follower_controller:
  ros__parameters:
    formation: {rho: 1.8, theta: 0.0}
/robot_4/follower_controller:
  ros__parameters:
    formation: {rho: 2.4, theta: 0.0}
/plant_simulator:               # only for simulated runs: behind the leader's start (0, 0, 45 deg)
  ros__parameters:
    initial_poses:
      robot_1: [-0.42, -0.42, 0.785]     # m, m, rad
      robot_2: [-0.85, -0.85, 0.785]
      robot_3: [-1.27, -1.27, 0.785]
      robot_4: [-1.70, -1.70, 0.785]
/team_guard:                    # the team stop authority (docs/hardware.md, "The team guard")
  ros__parameters:
    guard:
      arena_margin: 0.1         # m beyond arena.x/arena.y (negative: a keep-out band inside)
      min_distance: 0.38        # m: bodies of this size touch at 0.38 m (the column keeps
      #                           0.60 m; its slot swaps need the followers' safety filter)
      max_speed: 1.5            # m/s (top speed 1.3; the simulated run peaks at 0.94)
      jump_tolerance: 0.1       # m on top of max_speed * dt (a swapped body jumps >= 0.3 m)
      max_z: 0.3                # m: |z| of the rigid body origin (set for your markers)
      max_tilt: 0.35            # rad (20 deg) of the up axis from the vertical
      pose_timeout: 1.0         # s without a pose (the followers fail safe after 0.5 s)
      command_timeout: 0.5      # s without wheel_voltages from a follower that had published
    heartbeat_timeout: 0.0      # s, 0 = off; e.g. 1.0 with an operator heartbeat running
