# The default configuration = config/paper.yaml + this file.
# Each value below overrides a printed one; docs/paper_notes.md gives the evidence.
/**:
  ros__parameters:
    allow_condition_55_violation: false   # the corrected gains satisfy (55): refuse otherwise
    robot:
      K_tau: 0.2639             # N m/A: the printed unit "oz-in/A" is a typo (notes, item 1)
    plant:
      integrator: rk4           # integrate the plant finely under the 20 ms ZOH (item 6)
      dt: 0.001                 # s
      force_map: derived        # G^T B maps F and tau_d into (6) (item 3)
    observer:
      discretization: exact     # ZOH-exact observer update for the real, varying step (item 7)
      initialization: first_measurement   # pi_1(0) = z(0): no peaking at start (item 7)
    proposed:
      omega: [1.1, 1.1]         # condition (55) requires lambda_min(Omega) > 1 (item 4)
    comparison:
      omega: [1.1, 1.1]         # same adaptive law (32) for the comparison (item 4)
      input_map: generalized    # (60) is written in the pseudo-velocity coordinates (item 5)
      nn_sign: -1.0             # the NN compensates, consistent with (31) (item 5)
