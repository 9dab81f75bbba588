# The cpu profile: reductions that fit a 2-core machine (the arithmetic is in docs/training.md).
# Layer it after a task config: --config configs/qwm-rlpd/lift.yaml --config configs/profiles/cpu.yaml
train:
  utd: 2                  # 20 -> 2: the critic updates are ~95% of the FLOPs (10x)
  start_steps: 2000       # fewer random-policy steps before updates
  env_steps: 200000
  eval_every: 10000
  eval_episodes: 20       # 50 -> 20: evaluation episodes cost env time, not learning
  init_temperature: 0.05  # 1 -> 0.05: sparse rewards bound Q by 1, so alpha = 1 makes the actor chase entropy for the first ~10k updates, a third of a cpu run
  backup_entropy: false   # as EXPO's scripts: with success terminals the entropy bonus pays for staying alive (docs/training.md)
critic:
  ensemble_size: 5        # 10 -> 5 (2x); the random-2 min target still has 10 pairs to draw from
  hidden_sizes: [128, 128]  # 256 -> 128 (about 4x fewer hidden FLOPs)
actor:
  hidden_sizes: [128, 128]
flow:
  width: 128              # 256 -> 128 (about 4x)
  blocks: 2               # 3 -> 2
  sampling_steps: 5       # 10 -> 5 Euler steps (2x on every flow sample: acting, TD target)
  time_embedding_dim: 64
edit:
  hidden_sizes: [128, 128]
value:
  hidden_sizes: [128, 128]  # idql and awr's V: as the critic
fql:
  policy:
    hidden_sizes: [128, 128]  # FQL's one-step policy 4 x 512 -> 2 x 128, as the actor
expo:
  otf_samples: 4          # 8 + 8 -> 4 + 4 candidates (2x on the TD target)
  proposal: base_and_edited  # search candidates: base samples and their edits, the kind of set EXPO's OTF policy ranks; the only one that never lost to search off (docs/search.md, "When the search hurts")
world_model:
  model:
    hidden_sizes: [256, 256, 256]  # unchanged: trained once, offline
search:
  n: 4                    # 8 -> 4 candidates per node
  k: 1                    # 8 -> 1: the world model is deterministic, its K copies only draw K x more actions (K x the cost; success within noise of K 8: docs/search.md)
  depth: 2                # 4 -> 2 world-model steps
  n_leaf: 4
  mppi:                   # search.planner = mppi (configs/qwm-expo-mppi/): the tree above's 80 network rows per state
    horizon: 2            # 3 -> 2, the tree's depth
    iterations: 2         # 6 -> 2
    policy_samples: 2     # 24 -> 2
    elites: 3             # 64 -> 3; samples 0 then gives 9 sequences per iteration
tdmpc2:                   # agent tdmpc2 (configs/tdmpc2/): TD-MPC2's 5M model and planner scaled down (docs/training.md "TD-MPC2")
  model:
    latent_dim: 128       # 512 -> 128
    mlp_dim: 128          # 512 -> 128, as the critic
    encoder_dim: 128      # 256 -> 128
  mppi:                   # 512 x 6 = 3,072 sequences per decision -> 128 x 4 = 512 (about 6x fewer)
    iterations: 4         # 6 -> 4
    samples: 128          # 512 -> 128
    policy_samples: 8     # 24 -> 8
    elites: 16            # 64 -> 16
ezv2:                     # agent ezv2 (configs/ezv2/): EZ-V2's model and search scaled down (docs/training.md "EfficientZero V2")
  model:
    block_dim: 128        # 256 -> 128, as the critic
    head_dim: 128         # 256 -> 128
    projection_dim: 128   # 512 -> 128
  gumbel:                 # 16 arms x 32 simulations -> 8 x 16, at every decision and at the 6 reanalysed states of every window
    root_samples: 8
    policy_samples: 2
    simulations: 16
