# rlpd on can: the paper's settings (docs/training.md, the paper's appendix). Layer
# configs/profiles/cpu.yaml on top to fit 2 CPU cores: qwm train --config configs/rlpd/can.yaml --config configs/profiles/cpu.yaml
name: rlpd-can
task: can
agent: rlpd
replay:
  offline_data: data/can_ph.hdf5   # qwm collect --task can --quality ph --episodes 200 --out data/can_ph.hdf5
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
