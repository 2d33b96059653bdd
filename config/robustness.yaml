# Distribution of `wmr-formation robustness` (Monte-Carlo): every run draws its own plant,
# initial poses, noise, pose delay and loss from these ranges (seeded per run).
runs: 200
seed: 1
scenario: 1
controller: proposed
variant: default
duration: 125.66              # s
chunk: 50                     # runs per batch
windows: {transient: 5.0, command_after: 1.0, last_window: 20.0}
plant:                        # factor uniform in 1 +- spread (simulator only)
  m_c: 0.3                    # platform mass
  I_c: 0.3                    # platform inertia
  friction: 0.5               # viscous and Coulomb friction (57)
  K_tau: 0.1                  # motor torque constant
initial_pose: {position: 0.0, heading: 0.0}   # m, rad: uniform offsets per follower
noise_scale: {low: 1.0, high: 1.0}            # x the sensor noise of Section 4.1
delay_steps: [0]              # pose delay choices (control periods)
drop_probability: {low: 0.0, high: 0.0}       # share of poses lost
