# qwm-expo on square: the paper's settings (docs/training.md, the paper's appendix). Layer
# configs/profiles/cpu.yaml on top to fit 2 CPU cores: qwm train --config configs/qwm-expo/square.yaml --config configs/profiles/cpu.yaml
name: qwm-expo-square
task: square
agent: expo
replay:
  offline_data: data/square_ph.hdf5   # qwm collect --task square --quality ph --episodes 200 --out data/square_ph.hdf5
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
edit:
  beta: 0.05
expo:
  otf_samples: 8
  ema_rate: 0.001
world_model:
  path: runs/wm-square/world_model.pt   # qwm train-wm --data data/square_ph.hdf5 --out runs/wm-square
search:
  at: both
  n: 8
  k: 8
  depth: 4
  beam: 1
  n_leaf: 8
  lambda: 0.1
  agg_node: max
  agg_leaf: mean
  agg_branch: max
  combine: sum
