# The tuned values of the default variant (= paper.yaml + corrections.yaml + this file).
# config/corrections.yaml stays the record of corrections; every value here comes from a
# tuning run whose report, history and figures are in docs/tuning/<run>/:
#   proposed:   `wmr-formation tune config/tuning_proposed.yaml --generations 16
#               --popsize 12 --seed 1` -> docs/tuning/proposed/ (objective 75.72 -> 0.0388)
#   comparison: `wmr-formation tune config/tuning_comparison.yaml --generations 16
#               --popsize 12 --seed 1` -> docs/tuning/comparison/ (objective 6893 -> 2.15);
#               with the commanded peak penalized as for the proposed law the run found no
#               feasible candidate: docs/tuning/comparison_constrained/
# rbf.input, rbf.linear_width and rbf.angular_width are the proposed run's (both laws share
# the network input; the comparison run searched with the same input and widths fixed).
/**:
  ros__parameters:
    rbf:
      input: body_velocity                  # translation-invariant input (notes, item 15)
      linear_width: 1.9472331983686446      # m/s
      angular_width: 1.44861528824124       # rad/s
    proposed:
      delta: 0.11181175038309372
      eps_alpha: [0.02022125633446976, 0.02022125633446976]
      gamma_alpha: 0.5544694608286035
      gamma_w: [3.654767715776138, 2.3349469236477347]
      k_p: [13.677090738000034, 13.677090738000034]
      lambda_p: [3.4384010188937784, 3.4384010188937784]
      omega: [4.024976180162914, 4.024976180162914]
      sigma_w: [0.0032689930579042443, 0.0032689930579042443]
    comparison:   # docs/tuning/comparison/ (objective 6893 -> 2.15; k_1, k_2 end at their upper bounds)
      delta: 0.019934935036411448
      eps_alpha: [7.480299997942644, 7.480299997942644]
      gamma_alpha: 0.3436655911248105
      gamma_w: [0.05140912416494864, 0.35318203312210605]
      k_1: 9.995520540999419
      k_2: 48.5277081142974
      omega: [1.0100347195742125, 1.0100347195742125]
      sigma_w: [0.08519999144809907, 0.08519999144809907]
