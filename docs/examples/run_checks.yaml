# Thresholds for `wmr-formation metrics BAG --check docs/examples/run_checks.yaml`
# (wmr_formation_ros/core/checks.py).  Every key is optional; unknown keys are an error.
formation_error:              # ||e_i|| = ||h(p_i) - z_d|| of every follower (eq. (9))
  after_s: 10.0               # s, the transient left out
  max_m: 0.30                 # m
  rms_m: 0.15                 # m
saturation_share_max: 0.05    # share of control periods with a saturated wheel
min_distance_min_m: 0.5       # m, closest approach of any two robots (axle midpoints)
failsafe_events_max: 0        # fail-safe onsets (controller_state failsafe 0 -> 1)
control_period_misses_max: 0  # control periods without a voltage command
