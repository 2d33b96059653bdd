# The safety filter's study (issue #22, item 4): `wmr-formation robustness
# config/robustness_safety.yaml --output docs/robustness/safety` (and `--no-safety` for the
# same runs without the filter).  The team of config/lab_example.yaml (four 9 kg robots,
# figure-eight leader) in a column 0.6 m apart in a 7 x 6 m room (config/safety_lab.yaml:
# lab_example's own V cannot keep 0.4 m) with the plant family of config/robustness_lab.yaml,
# every run starting up to 0.3 m / 0.5 rad from the column's slots (at least 0.45 m apart) and
# swapping the slots of two random pairs of followers at random times (the robots must pass
# each other in the column), with mocap noise up to twice the lab file's and one control
# period of pose delay in half the runs.
runs: 1000
seed: 22
scenario: config/safety_lab.yaml
controller: proposed
variant: default
duration: 60.0                # s
chunk: 50                     # runs per batch
windows: {transient: 10.0, command_after: 1.0, last_window: 5.0}
plant:                        # factor uniform in 1 +- spread (simulator only)
  m_c: 0.2
  I_c: 0.3
  friction: 0.5
  K_tau: 0.1
  r: 0.02
initial_pose:                 # m, rad: uniform offsets from the file's starts, >= 0.45 m apart
  {position: 0.3, heading: 0.5, separation: 0.45}
noise_scale: {low: 1.0, high: 2.0}            # x the lab file's sensor noise
delay_steps: [0, 1]           # pose delay choices (control periods)
formation_swaps: {count: 2, window: [15.0, 45.0], transition_time: 3.0}
recovery_time: 12.0           # s: back within 2 cm after the start and after every change
safety:                       # every follower (docs/paper_notes.md, "Safety filter")
  enabled: true
  min_distance: 0.4           # m: the 0.45 x 0.38 m bodies touch at about 0.38 m
  lookahead: 0.05             # m
  rate: 8.0                   # 1/s: tuned on this study (docs/robustness/safety.md)
  sidestep: 6.0               # right-hand tie-break, tuned with it
  # no walls: the filter's arena rows are tested in test/test_core_safety.py
