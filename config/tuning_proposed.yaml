# Search space, evaluation set and objective of `wmr-formation tune` for the proposed
# controller (eqs. (29)-(33)).  Edit freely: bounds are [low, high], `log: true`
# searches on a log scale; `key[i]` tunes component i of a vector parameter.
controller: proposed
variant: corrected            # candidates start from paper.yaml + corrections.yaml
fixed:
  rbf.input: body_velocity    # the translation-invariant network input (notes, item 15)
parameters:
  proposed.delta: {low: 0.01, high: 0.2, log: true}
  proposed.k_p: {low: 3.0, high: 40.0, log: true}
  proposed.lambda_p: {low: 0.5, high: 10.0, log: true}
  proposed.gamma_w[0]: {low: 0.5, high: 200.0, log: true}
  proposed.gamma_w[1]: {low: 0.5, high: 200.0, log: true}
  proposed.sigma_w: {low: 1.0e-6, high: 0.1, log: true}
  proposed.gamma_alpha: {low: 0.05, high: 20.0, log: true}
  proposed.omega: {low: 1.01, high: 10.0, log: true}
  proposed.eps_alpha: {low: 0.02, high: 2.0, log: true}
  rbf.linear_width: {low: 0.1, high: 2.0, log: true}
  rbf.angular_width: {low: 0.1, high: 2.0, log: true}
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
  voltage_limit: 24.0         # V: commanded |u| above it after command_after is penalized
  penalty: 1.0                # per V (and per unit of weight norm above weight_bound)
  weight_bound: 1000.0
