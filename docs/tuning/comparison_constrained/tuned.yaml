# Tuned by `wmr-formation tune config/tuning_comparison.yaml` (comparison controller),
# 16 generations x 12 candidates, seed 1;
# objective 100.523 (initial 3537.8); report: docs/tuning/comparison_constrained/report.md
/**:
  ros__parameters:
    comparison:
      delta: 0.10393550480333197
      eps_alpha: [0.09298447805502834, 0.09298447805502834]
      gamma_alpha: 0.18848582708463535
      gamma_w: [0.07476188474206642, 0.5982208323015407]
      k_1: 0.20138277843799182
      k_2: 1.0006198378115527
      omega: [5.371790361967716, 5.371790361967716]
      sigma_w: [0.0643871614065425, 0.0643871614065425]
    rbf: {angular_width: 0.12826232276837388, input: body_velocity, linear_width: 0.10418629572810745}
