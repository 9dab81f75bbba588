# The paper's state-task matrix at the cpu profile (issue: results that outlive the machine):
# RLPD, QWM-RLPD, EXPO, QWM-EXPO x 3 seeds on each task, with each task's env-step budget the
# smallest at which EXPO leaves zero in plans/pilot-expo.yaml (docs/results.md, "Budgets"): Square
# 16,000 (its pilot: 0 at 4k, 8k and 12k, 0.10 at 16k); Lift and Can keep the 12,000 of their
# earlier studies (EXPO is above zero by 4k on Lift and by 8k on Can there). Tool Hang is not in
# it: EXPO stayed at zero to 48k in its pilot (0/100 final), so the rule gives it no budget yet.
# qwm sweep --plan plans/paper-state.yaml --slots 2 --threads 1 --stop-after 150m
study: paper-state
tasks: [lift, can, square]
env_steps: [12000, 12000, 16000]
minutes: [17, 30, 30]
systems: [rlpd, qwm-rlpd, expo, qwm-expo]
seeds: [0, 1, 2]
configs: [configs/profiles/cpu.yaml]
eval_points: 8
eval_episodes: 20
final_episodes: 100
pairs: ["qwm-expo expo", "qwm-rlpd rlpd"]
