# idql on can (IDQL, flow variant): the shared protocol with EXPO's critic and flow, and the
# method's own defaults (docs/training.md "Baselines"). Layer
# configs/profiles/cpu.yaml on top to fit 2 CPU cores: qwm train --config configs/idql/can.yaml --config configs/profiles/cpu.yaml
name: idql-can
task: can
agent: idql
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
value:
  hidden_sizes: [256, 256, 256]
idql:
  samples: 32             # best-of-N by min Q (IDQL / IFQL)
  expectile: 0.9          # sparse, long-horizon tasks (IDQL's default 0.7; qam's IFQL 0.9)
search:
  at: none
