#!/usr/bin/env python3
"""Markdown table of the pixel study (tools/pixel_study compare): QWM-EXPO against EXPO from pixels.

Reads <runs>/<agent>-pixel-libero_<task>-s<seed>/metrics.csv and prints one row per task and agent:
the evaluation success at every evaluation step (mean over the seeds that reached it, each seed's
value in brackets when there are several), the seeds, the last step and the normalised area under
the curve over the steps every seed reached (trapezoid area / step range, as `qwm plot`).
Usage: pixel_study_table.py RUNS_DIR "TASKS" "AGENTS"
"""
import csv
import glob
import os
import re
import sys


def eval_curve(run_dir):
    """{env_steps: success} of a run's eval_success_rate rows."""
    curve = {}
    with open(os.path.join(run_dir, "metrics.csv")) as f:
        for row in csv.DictReader(f):
            if row["metric"] == "eval_success_rate":
                curve[int(row["env_steps"])] = float(row["value"])
    return curve


def auc(curve, steps):
    """Trapezoid area of the curve over `steps` divided by their range."""
    if len(steps) < 2:
        return float("nan")
    area = sum((b - a) * (curve[a] + curve[b]) / 2 for a, b in zip(steps, steps[1:]))
    return area / (steps[-1] - steps[0])


def main():
    runs, tasks, agents = sys.argv[1], sys.argv[2].split(), sys.argv[3].split()
    rows = []
    all_steps = set()
    for task in tasks:
        for agent in agents:
            curves = {}
            for path in sorted(glob.glob(os.path.join(runs, f"{agent}-pixel-libero_{task}-s*"))):
                m = re.search(r"-s(\d+)$", path)
                if m and os.path.isfile(os.path.join(path, "metrics.csv")):
                    curves[int(m.group(1))] = eval_curve(path)
            curves = {seed: c for seed, c in curves.items() if c}
            if not curves:
                continue
            all_steps.update(*[c.keys() for c in curves.values()])
            rows.append((task, agent, curves))
    steps = sorted(all_steps)
    print("| task | agent | seeds | " + " | ".join(f"{s // 1000}k" for s in steps) + " | AUC |")
    print("|---|---|---|" + "---|" * len(steps) + "---|")
    for task, agent, curves in rows:
        cells = []
        for step in steps:
            values = [c[step] for _, c in sorted(curves.items()) if step in c]
            if not values:
                cells.append("")
            elif len(curves) == 1:
                cells.append(f"{values[0]:.1f}")
            else:
                cells.append(f"{sum(values) / len(values):.2f} ({', '.join(f'{v:.1f}' for v in values)})")
        shared = sorted(set.intersection(*[set(c) for c in curves.values()]))
        mean_curve = {s: sum(c[s] for c in curves.values()) / len(curves) for s in shared}
        seeds = ",".join(str(s) for s in sorted(curves))
        print(f"| libero_{task} | {agent} | {seeds} | " + " | ".join(cells) + f" | {auc(mean_curve, shared):.3f} |")


if __name__ == "__main__":
    main()
