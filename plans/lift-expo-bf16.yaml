# Learning parity of compute.dtype: bfloat16 (docs/performance.md "bfloat16 critic update"): EXPO on
# Lift in bfloat16 against the float32 runs of the same seeds in the lift-expo study (the same
# store, so the float32 cells are already there). qwm sweep --plan plans/lift-expo-bf16.yaml --slots 1
study: lift-expo
tasks: [lift]
env_steps: [12000]
minutes: [17]
systems: [expo, "expo compute.dtype=bfloat16 as=expo-bf16"]
seeds: [0, 1, 2]
configs: [configs/profiles/cpu.yaml]
eval_points: 6
eval_episodes: 20
final_episodes: 100
pairs: ["expo-bf16 expo"]
