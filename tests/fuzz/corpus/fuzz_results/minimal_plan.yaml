study: s
tasks: [lift, can]
env_steps: [6]
minutes: [1]
systems: [expo, "configs/x/{task}.yaml search.depth=2 as=deep"]
seeds: [0, 1]
pairs: ["deep expo"]
