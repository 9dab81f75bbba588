# awr on tool_hang (search with V: no Q, an advantage-weighted flow policy): the shared protocol, and the
# method's own defaults (docs/training.md "Baselines"). Layer
# configs/profiles/cpu.yaml on top to fit 2 CPU cores: qwm train --config configs/awr/tool_hang.yaml --config configs/profiles/cpu.yaml
name: awr-tool_hang
task: tool_hang
agent: awr
replay:
  offline_data: data/tool_hang_ph.hdf5   # qwm collect --task tool_hang --quality ph --episodes 200 --out data/tool_hang_ph.hdf5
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
flow:
  blocks: 3
  width: 256
  sampling_steps: 10
value:
  hidden_sizes: [256, 256, 256]
awr:
  expectile: 0.9          # V by expectile on r + gamma V'(s')
  beta: 1.0               # weights min(exp(A / beta), 20) (AWR); IQL's form is beta 0.1, max_weight 100
  max_weight: 20.0
search:
  at: none
