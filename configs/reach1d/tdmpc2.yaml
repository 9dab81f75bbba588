# tdmpc2 on the 1-D reach toy (envs/tasks/reach1d.h): its learning test. Seconds on 2 cores.
task: reach1d
agent: tdmpc2
replay:
  obs_keys: [state]
  capacity: 100000
train:
  start_steps: 200
  utd: 1
  batch: 64
  env_steps: 2000
  eval_every: 2000
  eval_episodes: 30
  checkpoint_every: 0
  log_every: 100
  horizon: 30
  lr: 0.001
tdmpc2:
  model:
    latent_dim: 16
    mlp_dim: 32
    encoder_dim: 32
  mppi:
    horizon: 3
    iterations: 2
    samples: 16
    policy_samples: 2
    elites: 4
