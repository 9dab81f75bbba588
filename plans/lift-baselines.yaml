# The paper's baselines on Lift (10 demos), cpu profile, EXPO's budget (was tools/lift_results with
# QWM_ALGORITHMS="idql fql awr dsrl qsm qam tdmpc2 ezv2"). qwm sweep --plan plans/lift-baselines.yaml --slots 2
study: lift-baselines
tasks: [lift]
env_steps: [12000]
minutes: [20]
systems: [expo, qwm-expo, idql, fql, awr, dsrl, qsm, qam, tdmpc2, ezv2]
seeds: [0, 1, 2]
configs: [configs/profiles/cpu.yaml]
eval_points: 6
eval_episodes: 20
final_episodes: 100
pairs: ["qwm-expo expo", "qwm-expo dsrl", "qwm-expo awr"]
