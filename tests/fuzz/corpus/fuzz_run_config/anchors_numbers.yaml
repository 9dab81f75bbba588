train: &t
  utd: 2
  gamma: 9.9e-1
world_model:
  model: {gaussian: yes, ensemble_size: 0x4}
  lr: .5
