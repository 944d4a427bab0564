#!/usr/bin/env python3
"""Prints the table of both pessimism statistics (issue 20 item 12) from the runs that
scripts/offline_reference_runs.sh re-planned: for each RUNS/<task>-<kind>/<learner>/<seed>, the
base learner's and LOOP's normalised scores on the same validation episodes
(RUN/pessimism/sweep.md), under planner.pessimism = member-variance and particle-std, at Table 4's
1/η and at 1/η / 28, and for each column how many pairs it lifts above the base and the mean
change in points.

usage: scripts/offline_pessimism_table.py RUNS_DIR
"""
import glob
import os
import re
import sys

COLUMNS = [("member-variance", False), ("particle-std", False),
           ("member-variance", True), ("particle-std", True)]


def parse(path):
    text = open(path).read()
    base = re.search(r"Validation episodes: base learner [-\d.]+ \(score ([-\d.]+)\)", text)
    if not base:
        return None
    rows = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 9 or not re.match(r"^\d+$", cells[0]):
            continue
        h, inv_eta, beta, sigma, _smooth, stat, _ret, score, _ms = cells
        rows[(stat, float(inv_eta))] = (float(score), h, beta, sigma)
    etas = sorted({k[1] for k in rows})
    if len(etas) != 2:
        return None
    out = {}
    for stat, scaled in COLUMNS:
        out[(stat, scaled)] = rows.get((stat, etas[0] if scaled else etas[1]))
    any_row = next(iter(rows.values()))
    setting = f"h {any_row[1]}, 1/η {etas[1]:g}, β_pess {any_row[2]}, σ {any_row[3]}"
    return float(base.group(1)), out, setting


def main():
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    found = []
    for path in sorted(glob.glob(os.path.join(sys.argv[1], "*", "*", "*", "pessimism", "sweep.md"))):
        parts = path.split(os.sep)
        dataset, learner, seed = parts[-5], parts[-4], parts[-3]
        parsed = parse(path)
        if parsed is None:
            print(f"skipped (incomplete): {path}", file=sys.stderr)
            continue
        found.append((dataset, learner, seed, *parsed))
    if not found:
        sys.exit(f"no finished RUN/pessimism/sweep.md under {sys.argv[1]}")
    print("| dataset | learner (Table 4 setting) | seed | base | member-variance, 1/η | "
          "particle-std, 1/η | member-variance, 1/η / 28 | particle-std, 1/η / 28 |")
    print("|---|---|---|---|---|---|---|---|")
    better = {c: 0 for c in COLUMNS}
    gains = {c: [] for c in COLUMNS}
    for dataset, learner, seed, base, cols, setting in found:
        name = learner.removeprefix("loop-").upper()
        cells = []
        for c in COLUMNS:
            v = cols[c]
            cells.append("—" if v is None else f"{v[0]:.1f}")
            if v is not None:
                better[c] += v[0] > base
                gains[c].append(v[0] - base)
        print(f"| {dataset} | {name} ({setting}) | {seed} | {base:.1f} | " + " | ".join(cells) + " |")
    n = len(found)
    print()
    for (stat, scaled), k in better.items():
        g = gains[(stat, scaled)]
        mean = sum(g) / len(g) if g else float("nan")
        print(f"{stat}, 1/η{' / 28' if scaled else ''}: above the base in {k} of {n}, "
              f"mean LOOP - base {mean:+.2f} points")


if __name__ == "__main__":
    main()
