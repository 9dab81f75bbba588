# QWM-EXPO against EXPO on Can (200 proficient demos), cpu profile, 5 seeds: the look-ahead's Can
# goal (docs/results.md). qwm sweep --plan plans/can-expo.yaml --slots 2
study: can-expo
tasks: [can]
env_steps: [12000]
minutes: [30]
systems: [expo, qwm-expo]
seeds: [0, 1, 2, 3, 4]
configs: [configs/profiles/cpu.yaml]
eval_points: 6
eval_episodes: 20
final_episodes: 100
pairs: ["qwm-expo expo"]
