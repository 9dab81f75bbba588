#!/usr/bin/env python3
"""The world-model quality tables of docs/models.md ("Measured quality"), from each task's report.json.

Prints three markdown tables: held-out PSNR (model / copy the current frame) per stream and
horizon with the autoencoder round trip, SSIM the same way, and the proprio MSE (model / copy).
Usage: pixel_study_quality.py WM_DIR "TASKS"   (reads WM_DIR/libero_<t>/report.json)
"""
import json
import os
import sys


def main():
    wm, tasks = sys.argv[1], sys.argv[2].split()
    reports = {}
    for t in tasks:
        path = os.path.join(wm, f"libero_{t}", "report.json")
        if os.path.isfile(path):
            with open(path) as f:
                reports[t] = json.load(f)
        else:
            print(f"(no {path}: not trained yet)", file=sys.stderr)
    horizons = sorted({h for r in reports.values() for h in r["proprio_mse"]}, key=int)
    head = " | ".join(f"h = {h}" for h in horizons)
    rule = "---|" * len(horizons)
    print(f"| task | stream | {head} | autoencoder round trip |\n|---|---|{rule}---|")
    for t, r in reports.items():
        for stream, q in r["streams"].items():
            cells = " | ".join(f"{q['psnr'][h]:.2f} / {q['copy_psnr'][h]:.2f}" for h in horizons)
            print(f"| libero_{t} | {stream} | {cells} | {r['reconstruction_psnr'][stream]:.2f} |")
    print(f"\n| task | stream | {head} |\n|---|---|{rule}")
    for t, r in reports.items():
        for stream, q in r["streams"].items():
            print(f"| libero_{t} | {stream} | " + " | ".join(f"{q['ssim'][h]:.3f} / {q['copy_ssim'][h]:.3f}" for h in horizons) + " |")
    print(f"\n| task | {head} | seconds |\n|---|{rule}---|")
    for t, r in reports.items():
        cells = " | ".join(f"{r['proprio_mse'][h]:.3f} / {r['copy_proprio_mse'][h]:.3f}" for h in horizons)
        print(f"| libero_{t} | {cells} | {r['seconds']:.0f} |")


if __name__ == "__main__":
    main()
