# QWM-EXPO against EXPO on Lift (10 demos), cpu profile, 5 seeds: the look-ahead's Lift goal
# (docs/results.md). Run: qwm sweep --plan plans/lift-expo.yaml --slots 2; report:
# qwm report --plan plans/lift-expo.yaml --out docs/results/lift-expo.md --figures docs/images/results --figures-link ../images/results
study: lift-expo
tasks: [lift]
env_steps: [12000]
minutes: [17]              # a run at 1 thread beside another (docs/results.md's 11-17 min)
systems: [expo, qwm-expo]
seeds: [0, 1, 2, 3, 4]
configs: [configs/profiles/cpu.yaml]
eval_points: 6
eval_episodes: 20
final_episodes: 100
pairs: ["qwm-expo expo"]
