# ezv2 on tool_hang: EfficientZero V2's defaults for state inputs (docs/training.md "EfficientZero V2"),
# with the demos in its replay as for the other agents (half of every batch of windows) and the
# shared protocol's start, budget and evaluation. Layer configs/profiles/cpu.yaml on top to fit 2
# CPU cores: qwm train --config configs/ezv2/tool_hang.yaml --config configs/profiles/cpu.yaml
name: ezv2-tool_hang
task: tool_hang
agent: ezv2
replay:
  offline_data: data/tool_hang_ph.hdf5   # qwm collect --task tool_hang --quality ph --episodes 200 --out data/tool_hang_ph.hdf5
  offline_ratio: 0.5
train:
  start_steps: 5000
  utd: 1                  # EZ-V2: about one update per agent step
  batch: 256              # windows per update
  gamma: 0.99
  lr: 0.0003
  env_steps: 1000000
  eval_every: 10000
  eval_episodes: 50
ezv2:
  unroll: 5
  gumbel:
    root_samples: 16
    policy_samples: 4
    simulations: 32
search:
  at: none
