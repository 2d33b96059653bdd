# Tuned by `wmr-formation tune config/tuning_proposed.yaml` (proposed controller),
# 16 generations x 12 candidates, seed 1;
# objective 0.0387921 (initial 75.7196); report: docs/tuning/proposed/report.md
/**:
  ros__parameters:
    proposed:
      delta: 0.11181175038309372
      eps_alpha: [0.02022125633446976, 0.02022125633446976]
      gamma_alpha: 0.5544694608286035
      gamma_w: [3.654767715776138, 2.3349469236477347]
      k_p: [13.677090738000034, 13.677090738000034]
      lambda_p: [3.4384010188937784, 3.4384010188937784]
      omega: [4.024976180162914, 4.024976180162914]
      sigma_w: [0.0032689930579042443, 0.0032689930579042443]
    rbf: {angular_width: 1.44861528824124, input: body_velocity, linear_width: 1.9472331983686446}
