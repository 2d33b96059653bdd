# A second lab file, a robot unlike config/lab_example.yaml: a 2.4 kg base of the Kobuki
# size class (70 mm wheels, 0.23 m track, 12 V motors geared 49.6:1, about 0.7 m/s top
# speed), three robots on a waypoint loop in a 3 x 2.5 m arena.  Representative values of
# the class (not a vendor datasheet): replace them with your robot's.
/**:
  ros__parameters:
    lab_file_version: 1
    scenario_name: lab_tiny
    scenario_duration: 60.0
    robots: [tiny_1, tiny_2, tiny_3]
    world_frame: world
    control_period: 0.02
    voltage_limit: 12.0
    arena:
      x: [-1.5, 1.5]
      y: [-1.25, 1.25]
    robot:
      b: 0.115        # m, half the track
      d: 0.0          # m, centre of mass on the axle
      m_c: 2.2        # kg
      m_w: 0.1        # kg
      I_c: 0.03       # kg m^2 (0.35 m disc, 2.2 kg)
      I_m: 1.0e-5     # kg m^2
      r: 0.035        # m
      n: 49.6         # gear ratio
      R_a: 5.0        # ohm
      L_a: 0.001      # H
      K_b: 0.0115     # V s/rad
      K_tau: 0.0115   # N m/A
    plant:
      friction_viscous: 0.014
      friction_coulomb: 0.02
      disturbance_amplitude: 0.0
    sensor:
      position_noise_std: 0.001
      heading_noise_std: 0.003
/virtual_leader:
  ros__parameters:
    leader:
      type: waypoints          # closed periodic spline through the points, at `speed`
      waypoints: [0.6, 0.0, 0.3, 0.45, -0.3, 0.45, -0.6, 0.0, -0.3, -0.45, 0.3, -0.45]   # m
      speed: 0.25              # m/s
/tiny_1/follower_controller:
  ros__parameters:
    formation: {rho: 0.5, theta: -0.7853981633974483}   # 0.5 m, -45 deg
/tiny_2/follower_controller:
  ros__parameters:
    formation: {rho: 0.5, theta: 0.7853981633974483}    # 0.5 m, +45 deg
/tiny_3/follower_controller:
  ros__parameters:
    formation: {rho: 0.8, theta: 0.0}                   # 0.8 m, straight behind
/plant_simulator:
  ros__parameters:
    initial_poses:
      tiny_1: [0.10, -0.50, 1.4]     # m, m, rad: 0.2 m from the slots
      tiny_2: [0.80, -0.55, 1.4]
      tiny_3: [0.45, -1.00, 1.4]
/team_guard:                    # the team stop authority (docs/hardware.md, "The team guard")
  ros__parameters:
    guard:
      arena_margin: 0.1         # m beyond arena.x/arena.y: the simulated run reaches y = 1.30 m
      min_distance: 0.25        # m: the simulated run passes 0.30 m (tiny_1/tiny_3 at 6.6 s);
      #                           0.35 m discs touch at 0.35 m: widen the formation first
      max_speed: 1.0            # m/s (top speed 0.7; the simulated run peaks at 0.58)
      jump_tolerance: 0.1       # m on top of max_speed * dt
      max_z: 0.3                # m: |z| of the rigid body origin (set for your markers)
      max_tilt: 0.35            # rad (20 deg) of the up axis from the vertical
      pose_timeout: 1.0         # s without a pose (the followers fail safe after 0.5 s)
      command_timeout: 0.5      # s without wheel_voltages from a follower that had published
    heartbeat_timeout: 0.0      # s, 0 = off
