#!/usr/bin/env python3
"""The Lift goal's table (tools/lift_goal): evaluation success against training wall time.

Reads <dir>/<algorithm>-lift-s<seed>/metrics.csv and prints, per run, every evaluation with the
training wall time at which it was taken, the first evaluation at or above the goal, and the last
and the best one inside the budget; then one row per algorithm over its runs that have spent their
budget, with the success averaged over the budget's wall time (each evaluation held until the
next, 0 before the first). Runs still short of their budget are listed as partial.

A resumed run restarts its wall_seconds at 0, so the wall time of a row is the sum of the earlier
segments' last values plus its own (the rows past a segment's last checkpoint were dropped on
resume, and the time spent on them is not counted).

Usage: lift_goal_table.py DIR [--budget-s 3600] [--goal 0.8]
       lift_goal_table.py --elapsed RUN_DIR   (training seconds a run has used, for the driver)
"""
import argparse
import collections
import glob
import os
import re
import statistics


def read_run(run_dir):
    """(evaluations as [(env_steps, wall_s, success)], {env_steps: wall_s}, wall seconds used)."""
    path = os.path.join(run_dir, "metrics.csv")
    if not os.path.exists(path):
        return [], {}, 0.0
    wall_at = {}  # env_steps -> training wall seconds
    offset, last, evaluations = 0.0, 0.0, []
    with open(path) as f:
        next(f)  # header
        for line in f:
            steps, metric, value = line.rstrip("\n").split(",")
            if metric == "wall_seconds":
                if float(value) < last:  # a resumed segment starts
                    offset += last
                last = float(value)
                wall_at[int(steps)] = offset + last
            elif metric == "eval_success_rate":
                evaluations.append((int(steps), wall_at.get(int(steps), offset + last), float(value)))
    return evaluations, wall_at, offset + last


def success_over_time(evaluations, budget_s):
    """The hour's time-averaged success: each evaluation's value held until the next, 0 before."""
    area = 0.0
    for (_, wall, value), following in zip(evaluations, evaluations[1:] + [(0, budget_s, 0.0)]):
        area += value * (min(following[1], budget_s) - wall)
    return area / budget_s


def mean_std(values):
    if not values:
        return "-"
    return f"{statistics.mean(values):.3f} +- {statistics.pstdev(values):.3f}"


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("dir", nargs="?")
    parser.add_argument("--budget-s", type=float, default=3600)
    parser.add_argument("--goal", type=float, default=0.8)
    parser.add_argument("--elapsed", metavar="RUN_DIR")
    args = parser.parse_args()
    if args.elapsed:
        print(int(read_run(args.elapsed)[2]))
        return
    if not args.dir:
        parser.error("give the results folder (or --elapsed RUN_DIR)")
    runs = collections.defaultdict(dict)  # algorithm -> seed -> evaluations in the budget
    steps_in_budget, partial = {}, {}
    for run_dir in sorted(glob.glob(os.path.join(args.dir, "*-lift-s*"))):
        m = re.match(r"(.+)-lift-s(\d+)$", os.path.basename(run_dir))
        if not m or not os.path.isdir(run_dir):
            continue
        evaluations, wall_at, seconds = read_run(run_dir)
        key = (m.group(1), int(m.group(2)))
        if seconds < args.budget_s and not os.path.exists(os.path.join(run_dir, "budget_spent")):
            partial[key] = seconds  # still running or stopped early: listed, left out of the means
        runs[key[0]][key[1]] = [e for e in evaluations if e[1] <= args.budget_s]
        steps_in_budget[key] = max((s for s, w in wall_at.items() if w <= args.budget_s), default=0)
    minutes = args.budget_s / 60
    print(f"| run | evaluations (env steps: success) | first >= {args.goal:.2f} | last in {minutes:.0f} min | best in {minutes:.0f} min | env steps trained in {minutes:.0f} min |")
    print("|---|---|---|---|---|---|")
    for algorithm, seeds in sorted(runs.items()):
        for seed, evaluations in sorted(seeds.items()):
            listed = ", ".join(f"{s // 1000}k: {v:.2f}" for s, _, v in evaluations) or "none"
            first = next((f"{v:.2f} at {s // 1000}k ({w / 60:.0f} min)" for s, w, v in evaluations if v >= args.goal), "not reached")
            last = f"{evaluations[-1][2]:.2f}" if evaluations else "-"
            best = f"{max(v for _, _, v in evaluations):.2f}" if evaluations else "-"
            steps = f"{steps_in_budget[(algorithm, seed)]:,}"
            name = f"{algorithm} s{seed}" + (f" (partial: {partial[(algorithm, seed)] / 60:.0f} min)" if (algorithm, seed) in partial else "")
            print(f"| {name} | {listed} | {first} | {last} | {best} | {steps} |")
    print()
    print(f"| algorithm | seeds | last evaluation in {minutes:.0f} min | best in {minutes:.0f} min | seeds reaching >= {args.goal:.2f} | minutes to first >= {args.goal:.2f} | success averaged over the {minutes:.0f} min |")
    print("|---|---|---|---|---|---|---|")
    for algorithm, all_seeds in sorted(runs.items()):
        seeds = {seed: e for seed, e in all_seeds.items() if (algorithm, seed) not in partial}
        lasts = [e[-1][2] for e in seeds.values() if e]
        bests = [max(v for _, _, v in e) for e in seeds.values() if e]
        firsts = [next((w / 60 for _, w, v in e if v >= args.goal), None) for e in seeds.values()]
        reached = [m for m in firsts if m is not None]
        to_goal = ", ".join(f"{m:.0f}" for m in reached) or "-"
        averaged = mean_std([success_over_time(e, args.budget_s) for e in seeds.values()])
        print(f"| {algorithm} | {len(seeds)} | {mean_std(lasts)} | {mean_std(bests)} | {len(reached)} of {len(seeds)} | {to_goal} | {averaged} |")


if __name__ == "__main__":
    main()
