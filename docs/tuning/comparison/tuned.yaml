# Tuned by `wmr-formation tune config/tuning_comparison.yaml` (comparison controller),
# 16 generations x 12 candidates, seed 1;
# objective 2.15059 (initial 6893.01); report: docs/tuning/comparison/report.md
/**:
  ros__parameters:
    comparison:
      delta: 0.019934935036411448
      eps_alpha: [7.480299997942644, 7.480299997942644]
      gamma_alpha: 0.3436655911248105
      gamma_w: [0.05140912416494864, 0.35318203312210605]
      k_1: 9.995520540999419
      k_2: 48.5277081142974
      omega: [1.0100347195742125, 1.0100347195742125]
      sigma_w: [0.08519999144809907, 0.08519999144809907]
    rbf: {angular_width: 1.44861528824124, input: body_velocity, linear_width: 1.9472331983686446}
