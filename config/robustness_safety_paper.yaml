# The safety filter's study on the paper's robot (issue #22, item 4): `wmr-formation robustness
# config/robustness_safety_paper.yaml --output DIR` (`--no-safety`: the same runs without it).
# Scenario 1's team and leader started in formation (config/safety_swap.yaml, its own swap
# removed) up to 0.8 m / 0.5 rad off, two random pairs of followers swapping slots at random
# times, the plant family of config/robustness.yaml, noise x1-2, pose delay 0-1 period.
runs: 1000
seed: 22
scenario: config/safety_swap.yaml
controller: proposed
variant: default
duration: 50.0                # s
chunk: 50
windows: {transient: 5.0, command_after: 1.0, last_window: 5.0}
plant:                        # factor uniform in 1 +- spread (simulator only)
  m_c: 0.3
  I_c: 0.3
  friction: 0.5
  K_tau: 0.1
initial_pose:                 # m, rad: uniform offsets from the slots, >= 1.0 m apart
  {position: 0.8, heading: 0.5, separation: 1.0}
noise_scale: {low: 1.0, high: 2.0}
delay_steps: [0, 1]
formation_swaps: {count: 2, window: [10.0, 35.0], transition_time: 6.0}
recovery_time: 10.0           # s: back within 2 cm after the start and after every change
safety:                       # every follower
  enabled: true
  min_distance: 0.9           # m: the robot is 0.8 m between its wheels
  lookahead: 0.1              # m
  rate: 16.0                  # 1/s: this robot brakes hard (24 V); tuned on 100-run subsets
  sidestep: 6.0
