# The EXPO pilot that chooses each task's budget for plans/paper-state.yaml: one seed on a long
# budget, 12 evaluation points; the budget is the smallest at which EXPO leaves zero
# (docs/results.md, "Budgets"). qwm sweep --plan plans/pilot-expo.yaml
study: pilot-expo
tasks: [square, tool_hang]
env_steps: [48000]
minutes: [120, 200]
systems: [expo]
seeds: [0]
configs: [configs/profiles/cpu.yaml]
eval_points: 12
eval_episodes: 20
final_episodes: 100
