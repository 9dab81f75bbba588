# RLPD on the 1-D reach toy (qwm/reach_env.h): the quick start and the learning test. Seconds on 2 cores.
task: reach1d
agent: rlpd
replay:
  obs_keys: [state]
  capacity: 100000
train:
  start_steps: 200
  utd: 2
  batch: 64
  env_steps: 3000
  eval_every: 3000
  backup_entropy: false   # on: the soft-Q entropy bonus makes staying alive beat reaching the goal
  eval_episodes: 30
  checkpoint_every: 0
  log_every: 100
  horizon: 30
critic:
  ensemble_size: 4
  hidden_sizes: [64, 64]
actor:
  hidden_sizes: [64, 64]
