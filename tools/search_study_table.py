#!/usr/bin/env python3
"""Markdown tables of the search study (tools/search_study table).

Reads every <study>/cells/<task>-<agent>-s<seed>-e<evalseed>.json written by
`qwm eval --compare-search --json` and prints, per task, agent and evaluation seed set, one row per
search setting: on - off of every checkpoint (with its 95 % paired interval) and the mean over
checkpoints. Usage: search_study_table.py STUDY_DIR VARIANTS_FILE [CELLS_FOLDER (default cells)]
"""
import collections
import glob
import json
import os
import re
import sys


T_975 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262}


def mean_with_interval(diffs):
    """The mean of the checkpoints' differences, with a t interval over them when there are >= 3."""
    if not diffs:
        return "-"
    mean = sum(diffs) / len(diffs)
    if len(diffs) < 3:
        return f"{mean:+.3f}"
    sd = (sum((d - mean) ** 2 for d in diffs) / (len(diffs) - 1)) ** 0.5
    half = T_975.get(len(diffs) - 1, 1.96) * sd / len(diffs) ** 0.5
    return f"{mean:+.3f} [{mean - half:+.3f}, {mean + half:+.3f}]"


def main():
    study, variants_file = sys.argv[1], sys.argv[2]
    cells = sys.argv[3] if len(sys.argv) > 3 else "cells"
    names = {}
    with open(variants_file) as f:
        for line in f:
            line = line.rstrip("\n")
            if "|" in line:
                name, overrides = line.split("|", 1)
                names[tuple(overrides.split())] = name
    groups = collections.defaultdict(dict)  # (task, agent, evalseed) -> seed -> json
    for path in sorted(glob.glob(os.path.join(study, cells, "*.json"))):
        m = re.match(r"(\w+)-([\w-]+)-s(\d+)-e(\d+)\.json$", os.path.basename(path))
        if not m:
            continue
        task, agent, seed, evalseed = m.groups()
        try:
            with open(path) as f:
                groups[(task, agent, evalseed)][int(seed)] = json.load(f)
        except json.JSONDecodeError:
            print(f"(skipping {path}: not a finished result)", file=sys.stderr)
    for (task, agent, evalseed), by_seed in sorted(groups.items()):
        seeds = sorted(by_seed)
        episodes = by_seed[seeds[0]]["off"]["episodes"]
        print(f"\n#### {task}, {agent}, evaluation seeds from {evalseed}, {episodes} episodes per cell\n")
        print("| search setting | " + " | ".join(f"s{s}: on - off [95 %]" for s in seeds)
              + " | mean on - off [95 % t over checkpoints] |")
        print("|---|" + "---|" * (len(seeds) + 1))
        print("| search off (success) | " + " | ".join(f"{by_seed[s]['off']['success_rate']:.2f}" for s in seeds)
              + f" | {sum(by_seed[s]['off']['success_rate'] for s in seeds) / len(seeds):.2f} |")
        rows = collections.OrderedDict()
        for s in seeds:
            for v in by_seed[s]["variants"]:
                key = tuple(v["overrides"])
                rows.setdefault(key, {})[s] = v
        for key, cells in rows.items():
            label = names.get(key, " ".join(key) or "cpu-default")
            parts, diffs = [], []
            for s in seeds:
                v = cells.get(s)
                if v is None:
                    parts.append("-")
                    continue
                diffs.append(v["difference"])
                parts.append(f"{v['on']['success_rate']:.2f}: {v['difference']:+.2f} "
                             f"[{v['interval'][0]:+.2f}, {v['interval'][1]:+.2f}]")
            print(f"| {label} | " + " | ".join(parts) + f" | {mean_with_interval(diffs)} |")


if __name__ == "__main__":
    main()
