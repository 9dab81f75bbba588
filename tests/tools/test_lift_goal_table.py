#!/usr/bin/env python3
"""tools/lift_goal_table.py on hand-made metrics: the numbers below are worked out by hand.

- qwm-rlpd s0, one segment, budget spent: 0.5 at 10k (600 s), 0.9 at 20k (1,200 s). First >= 0.8
  at 20 min; averaged over the hour (0.5 x 600 + 0.9 x 2,400) / 3,600 = 0.683.
- rlpd s0, resumed once: the first segment ends at 1,000 s (0.2 at 20k); the second restarts its
  clock, so 0.8 at 30k is at 1,000 + 500 s = 25 min, and 1.0 at 40k, at 1,000 + 2,700 s, falls
  outside the hour. Elapsed: 3,700 s. Averaged: (0.2 x 500 + 0.8 x 2,100) / 3,600 = 0.494.
- rlpd s1, 100 s and no budget_spent marker: listed as partial, left out of the means.
"""
import os
import subprocess
import sys
import tempfile

TABLE = os.path.join(os.path.dirname(__file__), "..", "..", "tools", "lift_goal_table.py")


def write_run(folder, name, rows, spent):
    os.makedirs(os.path.join(folder, name))
    with open(os.path.join(folder, name, "metrics.csv"), "w") as f:
        f.write("env_steps,metric,value\n")
        for steps, metric, value in rows:
            f.write(f"{steps},{metric},{value}\n")
    if spent:
        open(os.path.join(folder, name, "budget_spent"), "w").close()


def run(*args):
    return subprocess.run([sys.executable, TABLE, *args], check=True, capture_output=True, text=True).stdout


def expect(text, piece):
    if piece not in text:
        sys.exit(f"FAILED: {piece!r} not in\n{text}")


with tempfile.TemporaryDirectory() as folder:
    write_run(folder, "qwm-rlpd-lift-s0", [
        (10000, "wall_seconds", 600), (10000, "eval_success_rate", 0.5),
        (20000, "wall_seconds", 1200), (20000, "eval_success_rate", 0.9),
        (30000, "wall_seconds", 3600)], spent=True)
    write_run(folder, "rlpd-lift-s0", [
        (10000, "wall_seconds", 400), (20000, "wall_seconds", 1000), (20000, "eval_success_rate", 0.2),
        (21000, "wall_seconds", 10), (30000, "wall_seconds", 500), (30000, "eval_success_rate", 0.8),
        (40000, "wall_seconds", 2700), (40000, "eval_success_rate", 1.0)], spent=True)
    write_run(folder, "rlpd-lift-s1", [(1000, "wall_seconds", 100)], spent=False)

    table = run(folder)
    expect(table, "| qwm-rlpd s0 | 10k: 0.50, 20k: 0.90 | 0.90 at 20k (20 min) | 0.90 | 0.90 | 30,000 |")
    expect(table, "| rlpd s0 | 20k: 0.20, 30k: 0.80 | 0.80 at 30k (25 min) | 0.80 | 0.80 | 30,000 |")
    expect(table, "| rlpd s1 (partial: 2 min) | none | not reached |")
    expect(table, "| qwm-rlpd | 1 | 0.900 +- 0.000 | 0.900 +- 0.000 | 1 of 1 | 20 | 0.683 +- 0.000 |")
    expect(table, "| rlpd | 1 | 0.800 +- 0.000 | 0.800 +- 0.000 | 1 of 1 | 25 | 0.494 +- 0.000 |")
    expect(run("--elapsed", os.path.join(folder, "rlpd-lift-s0")), "3700")
    expect(run("--elapsed", os.path.join(folder, "absent")), "0")
print("lift_goal_table ok")
