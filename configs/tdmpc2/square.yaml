# tdmpc2 on square: TD-MPC2's defaults (docs/training.md "TD-MPC2"), with the demos in its replay as for
# the other agents (half of every batch of windows) and the shared protocol's start, budget and
# evaluation. Layer configs/profiles/cpu.yaml on top to fit 2 CPU cores:
# qwm train --config configs/tdmpc2/square.yaml --config configs/profiles/cpu.yaml
name: tdmpc2-square
task: square
agent: tdmpc2
replay:
  offline_data: data/square_ph.hdf5   # qwm collect --task square --quality ph --episodes 200 --out data/square_ph.hdf5
  offline_ratio: 0.5
train:
  start_steps: 5000
  utd: 1                  # TD-MPC2: one model and prior update per env step
  batch: 256              # windows per update
  gamma: 0.99
  lr: 0.0003
  env_steps: 1000000
  eval_every: 10000
  eval_episodes: 50
tdmpc2:
  model:
    latent_dim: 512
    mlp_dim: 512
    encoder_dim: 256
  horizon: 3
  mppi:
    horizon: 3
    iterations: 6
    samples: 512
    policy_samples: 24
    elites: 64
    temperature: 0.5
search:
  at: none
