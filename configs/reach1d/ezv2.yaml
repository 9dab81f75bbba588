# ezv2 on the 1-D reach toy (envs/tasks/reach1d.h): its learning test. Seconds on 2 cores.
task: reach1d
agent: ezv2
replay:
  obs_keys: [state]
  capacity: 100000
train:
  start_steps: 200
  utd: 1
  batch: 32
  env_steps: 1500
  eval_every: 1500
  eval_episodes: 30
  checkpoint_every: 0
  log_every: 100
  horizon: 30
  lr: 0.001
ezv2:
  warmup: 100
  model:
    latent_dim: 16
    block_dim: 32
    action_embed_dim: 8
    head_dim: 32
    projection_dim: 32
  gumbel:
    root_samples: 4
    policy_samples: 2
    simulations: 8
