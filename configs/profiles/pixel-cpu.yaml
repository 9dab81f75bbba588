# The pixel cpu profile: reductions that fit pixel training on a 2-core machine (the arithmetic is
# in docs/training.md "From pixels"). Layer it after a pixel task config:
#   qwm train --config configs/expo-pixel/libero_28.yaml --config configs/profiles/pixel-cpu.yaml
train:
  utd: 1                  # 20 -> 1: an update from pixels costs ~2 conv-trunk passes per image per sample
  batch: 32               # 256 -> 32: the conv trunk is ~97 % of an update's FLOPs, linear in the batch
  start_steps: 1000       # fewer random-policy steps before updates
  env_steps: 12000       # six runs (2 tasks x 3 seeds) two at a time fit one 3-hour session on 2 cores
  eval_every: 2000
  eval_episodes: 10       # 20 -> 10: a pixel episode renders two cameras every step
  init_temperature: 0.05  # as configs/profiles/cpu.yaml: sparse rewards bound Q by 1
  backup_entropy: false
critic:
  ensemble_size: 5        # 10 -> 5, as the state cpu profile
  hidden_sizes: [128, 128]
actor:
  hidden_sizes: [128, 128]
flow:
  width: 128
  blocks: 2
  sampling_steps: 5
  time_embedding_dim: 64
edit:
  hidden_sizes: [128, 128]
expo:
  otf_samples: 4
pixel:
  image_size: 64          # 128 -> 64: 4x fewer pixels to render, store and convolve
  conv_channels: 16       # 32 -> 16: ~4x fewer conv FLOPs (3x3 convs are quadratic in the width)
search:                   # QWM from pixels (configs/qwm-expo-pixel): as the state cpu profile, K kept > 1
  n: 4                    # 8 -> 4 candidates per node
  k: 2                    # 8 -> 2: the video world model is stochastic, so K > 1 still means something
  depth: 2                # 4 -> 2 world-model steps (each decodes both cameras and re-encodes them)
  n_leaf: 4               # 8 -> 4
video_world_model:
  steps: 5000             # 10,000 -> 5,000 denoiser steps
  autoencoder_steps: 2000 # 3,000 -> 2,000
  model:
    width: 32             # 64 -> 32 U-Net channels: ~4x fewer FLOPs per world-model call
