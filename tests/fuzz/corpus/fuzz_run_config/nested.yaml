video_world_model:
  horizons: [1, 2]
  model:
    autoencoder: {width: 2, downsamples: 1}
