# qwm-expo from pixels on libero_79: EXPO from pixels (configs/expo-pixel/libero_79.yaml) with the
# video world model's search choosing the actions while collecting, the paper's pixel setting
# (docs/search.md "From pixels"; search.at: both searches at evaluation too). Train the world model
# first, then layer configs/profiles/pixel-cpu.yaml on top to fit 2 CPU cores:
#   qwm train-vwm --data data/libero_79.hdf5 --out wm/libero_79 --config configs/profiles/pixel-cpu.yaml
#   qwm train --config configs/qwm-expo-pixel/libero_79.yaml --config configs/profiles/pixel-cpu.yaml
name: qwm-expo-pixel-libero_79
task: libero_79
agent: expo
replay:
  offline_data: data/libero_79.hdf5   # qwm collect --task libero_79 --episodes 50 --out data/libero_79.hdf5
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
video_world_model:
  path: wm/libero_79/video_world_model.pt   # qwm train-vwm --data data/libero_79.hdf5 --out wm/libero_79
search:
  at: sample             # search while collecting only, as the paper does from pixels
  n: 8
  k: 8
  depth: 4
  beam: 1
  n_leaf: 8
  lambda: 0.1
  agg_node: max
  agg_leaf: mean
