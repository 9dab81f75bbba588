# dsrl on can (DSRL): the shared protocol with EXPO's critic and flow, and the
# method's own defaults (docs/training.md "Baselines"). Layer
# configs/profiles/cpu.yaml on top to fit 2 CPU cores: qwm train --config configs/dsrl/can.yaml --config configs/profiles/cpu.yaml
name: dsrl-can
task: can
agent: dsrl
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
actor:
  hidden_sizes: [256, 256]   # the noise-space actor pi_W (tanh-Gaussian)
dsrl:
  noise_scale: 1.5        # DSRL's noise bound (qam's re-implementation: 1.0)
search:
  at: none
