"""Where Deadly Corridor episodes end: ``python experiments/corridor.py [--last N] RESULT...`` prints, for each
result folder (or run directory), a markdown row from its last N training episodes (default 500; the episode
rows of ``metrics.csv``) and its greedy evaluation (``evaluation.json``, where there is one).

Deadly Corridor pays the distance gained toward the vest (about +2,000 to reach it) and -100 at death, so a
return above 1,500 is an episode that reached the vest. The columns: the share of episodes that ended in death
(health 0 or less), their mean length (agent steps) and kills, the median return, the share reaching the vest,
where the player stood when the episode ended (``position_x`` in map units, in bins of 200; runs older than
that column print "-"), and the greedy episodes' mean and median return and the number of them reaching the
vest."""

import argparse
import csv
import json
from pathlib import Path

import numpy as np

VEST = 1500.0  # a return above this reached the vest
BINS = np.arange(-200, 1801, 200)  # position_x edges, map units: the corridor runs from x ~ 0 to the vest at ~1,300


def training_row(folder: Path, last: int) -> str:
    with open(folder / "metrics.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["kind"] == "episode"][-last:]
    if not rows:
        raise SystemExit(f"{folder}: metrics.csv has no episode rows")
    ret = np.array([float(r["return"]) for r in rows])
    dead = np.array([r["health"] != "" and float(r["health"]) <= 0 for r in rows])
    length = np.array([float(r["length"]) for r in rows])
    kills = np.array([float(r["kills"]) for r in rows])
    x = [float(r["position_x"]) for r in rows if r.get("position_x")]
    if x:
        counts, _ = np.histogram(x, BINS)
        where = " ".join(f"{int(lo)}:{c / len(x):.0%}" for lo, c in zip(BINS[:-1], counts) if c / len(x) >= 0.005)
    else:
        where = "-"
    return (f"{len(rows)} | {dead.mean():.1%} | {length.mean():.1f} | {kills.mean():.2f} | {np.median(ret):.0f} | "
            f"{(ret > VEST).mean():.1%} | {where}")


def greedy_row(folder: Path) -> str:
    path = folder / "evaluation.json"
    if not path.exists():
        return "- | - | -"
    returns = np.array([e["return"] for e in json.loads(path.read_text())["per_episode"]])
    return f"{returns.mean():.2f} | {np.median(returns):.0f} | {(returns > VEST).sum()} of {len(returns)}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="+", type=Path)
    parser.add_argument("--last", type=int, default=500, help="training episodes to read, from the end")
    args = parser.parse_args()
    if args.last < 1:
        parser.error(f"--last must be at least 1, got {args.last}")
    print("| run | training episodes (last) | deaths | length | kills | median return | reach the vest | "
          "where they end (position_x bin: share) | greedy mean | greedy median | greedy at the vest |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for folder in args.folders:
        print(f"| {folder.name} | {training_row(folder, args.last)} | {greedy_row(folder)} |")


if __name__ == "__main__":
    main()
