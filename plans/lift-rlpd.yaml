# QWM-RLPD against RLPD on Lift (10 demos), cpu profile, 30,000 env steps (was tools/lift_results'
# RLPD pair). qwm sweep --plan plans/lift-rlpd.yaml --slots 2
study: lift-rlpd
tasks: [lift]
env_steps: [30000]
minutes: [19]
systems: [rlpd, qwm-rlpd]
seeds: [0, 1, 2]
configs: [configs/profiles/cpu.yaml]
eval_points: 6
eval_episodes: 20
final_episodes: 100
pairs: ["qwm-rlpd rlpd"]
