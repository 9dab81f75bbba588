# expo from pixels on libero_60: the paper's EXPO settings with the DrQ-v2 encoder in front
# (docs/training.md "From pixels"). Layer configs/profiles/pixel-cpu.yaml on top to fit 2 CPU cores:
#   qwm train --config configs/expo-pixel/libero_60.yaml --config configs/profiles/pixel-cpu.yaml
name: expo-pixel-libero_60
task: libero_60
agent: expo
replay:
  offline_data: data/libero_60.hdf5   # qwm collect --task libero_60 --episodes 50 --out data/libero_60.hdf5
  offline_ratio: 0.5
  capacity: 100000
train:
  start_steps: 5000
  utd: 20
  batch: 256
  gamma: 0.99
  tau: 0.005
  lr: 0.0003
  env_steps: 500000
  eval_every: 10000
  eval_episodes: 20      # LIBERO's protocol: 20 seeded episodes per task
  horizon: 600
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
pixel:
  image_size: 128
  cameras: [agentview_rgb, eye_in_hand_rgb]
  proprio_keys: [ee_pos, ee_ori, gripper_states, joint_states]
  conv_channels: 32
  conv_layers: 4
  feature_dim: 50
  shift_pad: 4
search:
  at: none               # QWM from pixels needs the video world model (not built yet)
