# qwm-awr on tool_hang: the paper's "search with V" (awr scored by V in the tree search, docs/search.md),
# with awr's defaults (docs/training.md "Baselines"). Layer
# configs/profiles/cpu.yaml on top to fit 2 CPU cores: qwm train --config configs/qwm-awr/tool_hang.yaml --config configs/profiles/cpu.yaml
name: qwm-awr-tool_hang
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
world_model:
  path: runs/wm-tool_hang/world_model.pt   # qwm train-wm --data data/tool_hang_ph.hdf5 --out runs/wm-tool_hang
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
