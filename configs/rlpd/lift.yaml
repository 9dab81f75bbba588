# rlpd on lift: the paper's settings (docs/training.md, the paper's appendix). Layer
# configs/profiles/cpu.yaml on top to fit 2 CPU cores: qwm train --config configs/rlpd/lift.yaml --config configs/profiles/cpu.yaml
name: rlpd-lift
task: lift
agent: rlpd
replay:
  offline_data: data/lift_ph.hdf5   # qwm collect --task lift --quality ph --episodes 200 --out data/lift_ph.hdf5
  filter_key: 10_demos             # the paper's Lift setting: a 10-episode subset
  offline_ratio: 0.5
train:
  start_steps: 5000
  utd: 20
  batch: 256
  gamma: 0.99
  tau: 0.005
  lr: 0.0003
  env_steps: 1000000
  eval_every: 10000
  eval_episodes: 50
  backup_entropy: true
critic:
  ensemble_size: 10
  hidden_sizes: [256, 256]
  layer_norm: true
actor:
  hidden_sizes: [256, 256]
search:
  at: none
