# Search space, evaluation set and objective of `wmr-formation tune` for the comparison
# controller (eqs. (60)-(61)).  Edit freely: bounds are [low, high], `log: true`
# searches on a log scale; `key[i]` tunes component i of a vector parameter.
controller: comparison
variant: corrected            # candidates start from paper.yaml + corrections.yaml
fixed:
  rbf.input: body_velocity    # the translation-invariant network input (notes, item 15)
  # both laws share rbf.*: the widths are the proposed run's (config/tuned.yaml)
  rbf.linear_width: 1.9472331983686446
  rbf.angular_width: 1.44861528824124
parameters:
  comparison.k_1: {low: 0.05, high: 10.0, log: true}
  comparison.k_2: {low: 0.2, high: 50.0, log: true}
  comparison.delta: {low: 0.01, high: 0.5, log: true}
  comparison.gamma_w[0]: {low: 0.05, high: 200.0, log: true}
  comparison.gamma_w[1]: {low: 0.05, high: 200.0, log: true}
  comparison.sigma_w: {low: 1.0e-6, high: 0.1, log: true}
  comparison.gamma_alpha: {low: 0.05, high: 20.0, log: true}
  comparison.omega: {low: 1.01, high: 10.0, log: true}
  comparison.eps_alpha: {low: 0.05, high: 10.0, log: true}
evaluation:
  scenarios: [1, 2, 3]
  duration: 125.66            # s, the full run: the drift after converging is the target
  transient: {1: 5.0, 2: 5.0, 3: 40.0}   # s: ||e|| is judged from here to the end
  command_after: 1.0          # s: commanded |u| <= voltage_limit from here on
  last_window: 20.0           # s
  plants:                     # perturbed plants beside the nominal one (simulator only)
    count: 2
    seed: 1
    spread: {m_c: 0.3, I_c: 0.3, friction: 0.5, K_tau: 0.1, r: 0.05}
  delay_steps: [0, 1]         # pose delays (control periods) to include
  noise_scale: 1.0            # x the sensor noise of Section 4.1
objective:
  rms: 1.0                    # mean rms ||e|| in the window
  max: 0.5                    # max ||e|| in the window
  last: 1.0                   # max over runs of rms ||e|| in the last window
  effort: 0.001               # mean rms u (V)
  # Law (60) has no saturating term: with the commanded peak penalized above 24 V the
  # search drives k_1, k_2 to their bounds and the network off, and tracks 1.1 m rms
  # (docs/tuning/comparison_constrained/report.md).  The actuator saturates what it
  # applies anyway, so the comparison is tuned for tracking under saturation:
  voltage_limit: 1.0e9        # V: commanded |u| above it after command_after is penalized
  penalty: 1.0                # per V (and per unit of weight norm above weight_bound)
  weight_bound: 1000.0
