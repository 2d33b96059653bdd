# Every number of Section 4.1 of the paper, as printed, converted to SI (REP 103).
#
# This file is a ROS 2 parameter file: the nodes load it with --params-file and the
# offline simulator (wmr-formation simulate) reads the same keys.  It is the
# `paper` variant.  The shipped default is this file followed by
# config/corrections.yaml, which overrides only the values that docs/paper_notes.md
# shows must change for the controller to work, each with its evidence.
# Scenario-specific values (leader, initial poses, formation vectors) live in
# config/scenario_<k>.yaml, one file per scenario.
/**:
  ros__parameters:
    world_frame: world
    control_period: 0.02        # s, controller sampling time ("Euler ... 20 ms")
    voltage_limit: 24.0         # V, per-wheel actuator saturation |u_a| <= 24 V
    # The printed Omega violates condition (55) (docs/paper_notes.md, item 2): the followers
    # refuse such gains unless this is true; they then only warn.
    allow_condition_55_violation: true
    robot:                      # physical parameters, Table I / Section 4.1
      b: 0.4                    # m, half the distance between the driving wheels (2b = track)
      d: 0.1                    # m, centre of mass P_c to axle midpoint P_0
      m_c: 10.0                 # kg, platform mass without wheels and rotors
      m_w: 0.5                  # kg, one wheel plus its rotor
      I_c: 3.0                  # kg m^2, platform inertia about the vertical through P_c
      I_m: 0.006                # kg m^2, wheel + rotor inertia about a wheel diameter
      r: 0.25                   # m, wheel radius
      n: 62.55                  # -, gear ratio
      R_a: 1.6                  # ohm, armature resistance
      L_a: 0.48                 # H, armature inductance (neglected by eq. (4), as in the paper)
      K_b: 0.019                # V s/rad, back-EMF constant
      K_tau: 0.00186353         # N m/A: printed "0.2639 oz-in/A" = 0.2639 * 0.00706155 N m/A
    plant:
      integrator: euler         # "Euler approximation with a sampling time of 20 ms"
      dt: 0.02                  # s, plant integration step (zero-order hold on the voltages)
      force_map: printed        # F_bar = B_bar^T F, tau_bar_d = B_bar^T tau_d, as printed below (6)
      friction_viscous: 0.5     # eq. (57): F = 0.5 v + 0.8 sgn(v)
      friction_coulomb: 0.8
      disturbance_amplitude: 2.0   # eq. (58): tau_d = 2 sin(0.05 t) (1, 1)
      disturbance_frequency: 0.05  # rad/s
    sensor:
      position_noise_std: 0.003    # m, on x and y
      heading_noise_std: 0.005     # rad, on phi
      seed: 0
    observer:
      discretization: euler     # Euler at the control period, as the paper's simulation
      initialization: zero      # pi_1(0) = pi_2(0) = 0, as printed
      velocity_limit: 0.0       # m/s, saturation of pi_2/delta; 0 = none (not printed)
    rbf:                        # 13 hidden nodes, identical for k = 1, 2, eq. (17)
      input: paper              # x_hat = (x, y, phi, v1_hat, v2_hat) as printed (notes, item 15)
      centers: [-6.0, -5.0, -4.0, -3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
      widths: [5.0, 5.0, 5.0, 5.0, 5.0, 5.0, 5.0, 5.0, 5.0, 5.0, 5.0, 5.0, 5.0]
      # Not in the paper: the grid of the translation-invariant input `body_velocity`
      # (x_hat = (v1_hat, v2_hat), notes item 15); used only when input is body_velocity.
      linear_centers: [-1.0, -0.5, 0.0, 0.5, 1.0, 1.5, 2.0]   # m/s
      angular_centers: [-1.0, -0.5, 0.0, 0.5, 1.0]            # rad/s
      linear_width: 0.5         # m/s
      angular_width: 0.5        # rad/s
    controller: proposed        # proposed | comparison
    proposed:                   # eqs. (29)-(33)
      delta: 0.04               # high-gain observer parameter
      gamma_1: 2.0              # observer polynomial s^2 + gamma_1 s + 1
      k_p: [10.0, 10.0]         # diag(k_p) = 10 I_2
      lambda_p: [5.0, 5.0]      # diag(Lambda_p) = 5 I_2
      gamma_w: [10.0, 15.0]     # gamma_W1, gamma_W2
      sigma_w: [1.0e-5, 1.0e-5]
      gamma_alpha: 2.0
      omega: [1.0e-5, 1.0e-15]  # Omega = diag(omega_1, omega_2)
      eps_alpha: [0.08, 0.075]
      alpha_m0: [0.0, 0.0]      # design constant alpha_M^0 of (32), printed as 0
      alpha_m_initial: [0.0, 0.0]
    comparison:                 # eqs. (60)-(61), the controller of ref. [26]
      k_1: 2.0
      k_2: 10.0
      delta: 0.2
      gamma_1: 2.0
      gamma_w: [10.0, 15.0]     # "NN gains similar to the proposed controller"
      sigma_w: [1.0e-5, 1.0e-5]
      gamma_alpha: 10.0
      omega: [1.0e-5, 1.0e-15]
      eps_alpha: [5.0, 2.0]
      alpha_m0: [0.0, 0.0]
      alpha_m_initial: [0.0, 0.0]
      input_map: wheel          # (60) read literally: its two components are the wheel voltages
      nn_sign: 1.0              # +W^T xi in (60) as printed, with adaptive law (31)
