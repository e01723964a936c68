#!/usr/bin/env python3
"""Prints summary.csv of a grid sweep as the Markdown table in experiments/sensitivity/README.md."""
import csv
import sys

path = sys.argv[1] if len(sys.argv) > 1 else "experiments/sensitivity/results/summary.csv"
rows = list(csv.DictReader(open(path)))
key = [k for k in rows[0] if k not in ("name", "config") and "." in k][0]
print(f"| config | {key} | success | median rollouts | limits hit | final peak speed (m/s) | final peak accel (m/s^2) | worst seed final peak speed / accel | explorations redrawn |")
print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
for r in rows:
    f = lambda k, fmt: (fmt.format(float(r[k])) if r.get(k) else "-")
    print(f"| {r['config']} | {r[key]} | {f('success_rate', '{:.2f}')} | {f('rollouts_to_success_median', '{:g}')} "
          f"| {f('limits_hit_rate', '{:.1%}')} | {f('final_peak_speed_median', '{:.2f}')} | {f('final_peak_acceleration_median', '{:.1f}')} | {f('final_peak_speed_max', '{:.2f}')} / {f('final_peak_acceleration_max', '{:.1f}')} "
          f"| {f('redrawn_rate', '{:.1%}')} |")
