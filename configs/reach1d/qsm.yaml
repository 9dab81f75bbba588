# qsm on the 1-D reach toy (envs/tasks/reach1d.h): the baselines' learning test. Seconds on 2 cores.
task: reach1d
agent: qsm
replay:
  obs_keys: [state]
  capacity: 100000
train:
  start_steps: 200
  utd: 2
  batch: 64
  env_steps: 3000
  eval_every: 3000
  backup_entropy: false
  eval_episodes: 30
  checkpoint_every: 0
  log_every: 100
  horizon: 30
critic:
  ensemble_size: 4
  hidden_sizes: [64, 64]
flow:
  width: 64
  blocks: 1
  time_embedding_dim: 16
  sampling_steps: 5
  clip_each_step: true
qsm:
  beta: 3.0
  bc_weight: 10.0
