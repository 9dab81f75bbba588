? [a, b]
: 1
train: {~: 2}
