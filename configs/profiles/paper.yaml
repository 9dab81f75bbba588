# The paper profile: the per-task configs already hold the paper's settings; this file exists so
# that scripts can name a profile either way (--config configs/profiles/paper.yaml changes nothing
# but the thread count: one LibTorch thread per process).
threads: 1
