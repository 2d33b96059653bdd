# The tuned values of the default variant (= paper.yaml + corrections.yaml + this file).
# Placeholder until the tuner's result is written here.
/**:
  ros__parameters:
    rbf:
      input: body_velocity
