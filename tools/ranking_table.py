#!/usr/bin/env python3
"""Markdown table of `qwm diagnose --ranking` results: one row per <folder>/<name>/ranking.json.

Usage: tools/ranking_table.py FOLDER (e.g. results/lift-critic/returns). The columns are the
fields of docs/search.md "Ranking quality" and, when the runs had --rollouts, "Is the critic the
limit?".
"""
import glob
import json
import os
import sys

COLUMNS = [("states", "states", "{}"), ("return_states", "states whose returns differ", "{}"),
           ("critic_return_spearman", "Spearman with G: critic alone Q(s, a)", "{:+.3f}"),
           ("oracle_return_spearman", "V(s1), simulator", "{:+.3f}"),
           ("model_return_spearman", "V(s1), learned model", "{:+.3f}"),
           ("return_split_spearman", "G's split-half Spearman", "{:+.3f}"),
           ("noise_return_spearman", "less noise (--candidate-noise)", "{:+.3f}"),
           ("critic_return_regret", "G lost by the critic's pick", "{:.3f}"),
           ("mean_return", "mean G", "{:.3f}")]


def main():
    folder = sys.argv[1]
    print("| checkpoint | " + " | ".join(title for _, title, _ in COLUMNS) + " |")
    print("|---|" + "---|" * len(COLUMNS))
    for path in sorted(glob.glob(os.path.join(folder, "*", "ranking.json"))):
        with open(path) as f:
            r = json.load(f)
        cells = [fmt.format(r[key]) if key in r else "-" for key, _, fmt in COLUMNS]
        print(f"| {os.path.basename(os.path.dirname(path))} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
