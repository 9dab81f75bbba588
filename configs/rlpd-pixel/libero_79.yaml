# rlpd from pixels on libero_79: the paper's RLPD settings with the DrQ-v2 encoder in front
# (docs/training.md "From pixels"). Layer configs/profiles/pixel-cpu.yaml on top to fit 2 CPU cores:
#   qwm train --config configs/rlpd-pixel/libero_79.yaml --config configs/profiles/pixel-cpu.yaml
name: rlpd-pixel-libero_79
task: libero_79
agent: rlpd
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
  backup_entropy: true
critic:
  ensemble_size: 10
  hidden_sizes: [256, 256]
  layer_norm: true
actor:
  hidden_sizes: [256, 256]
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
