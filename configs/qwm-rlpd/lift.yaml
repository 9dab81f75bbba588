# qwm-rlpd on lift: the paper's settings (docs/training.md, the paper's appendix). Layer
# configs/profiles/cpu.yaml on top to fit 2 CPU cores: qwm train --config configs/qwm-rlpd/lift.yaml --config configs/profiles/cpu.yaml
name: qwm-rlpd-lift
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
world_model:
  path: runs/wm-lift/world_model.pt   # qwm train-wm --data data/lift_ph.hdf5 --out runs/wm-lift --config <this file> (10 demos)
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
