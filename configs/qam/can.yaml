# qam on can (QAM): the shared protocol with EXPO's critic and flow, and the
# method's own defaults (docs/training.md "Baselines"). Layer
# configs/profiles/cpu.yaml on top to fit 2 CPU cores: qwm train --config configs/qam/can.yaml --config configs/profiles/cpu.yaml
name: qam-can
task: can
agent: qam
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
  backup_entropy: false
critic:
  ensemble_size: 10
  hidden_sizes: [256, 256, 256]
  layer_norm: true
flow:
  blocks: 3
  width: 256
  sampling_steps: 10
qam:
  beta: 0.3               # qam's default (1 to 10 on manipulation in its paper)
  grad_clip: 1.0
search:
  at: none
