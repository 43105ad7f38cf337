"""Training scores by window: ``python experiments/windows.py [--episodes W | --steps W] RESULT...`` prints,
for each result folder (or run directory), the mean over the episodes in each window of W episodes (default 500)
or of W agent steps, of the kills on Defend The Center and of the return elsewhere, and the mean absolute change
from one episode to the next (how much the scores swing with the exploration noise)."""

import argparse
import csv
from pathlib import Path

import numpy as np
import yaml


def episodes_of(folder: Path):
    config_path = folder / ".hydra" / "config.yaml" if (folder / ".hydra").is_dir() else folder / "config.yaml"
    scenario = yaml.safe_load(config_path.read_text())["env"]["scenario"]
    metric = "kills" if scenario == "defend_the_center" else "return"
    with open(folder / "metrics.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["kind"] == "episode"]
    return metric, np.array([int(r["step"]) for r in rows]), np.array([float(r[metric]) for r in rows])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="+", type=Path)
    how = parser.add_mutually_exclusive_group()
    how.add_argument("--episodes", type=int, default=None)
    how.add_argument("--steps", type=int, default=None)
    args = parser.parse_args()
    for folder in args.folders:
        metric, steps, values = episodes_of(folder)
        if args.steps:
            edges = np.arange(0, steps[-1] + args.steps, args.steps)
            which = np.searchsorted(edges, steps, side="left") - 1
            unit = f"{args.steps:,} steps"
        else:
            width = args.episodes or 500
            which = np.arange(len(values)) // width
            unit = f"{width} episodes"
        means = [values[which == w].mean() for w in range(which.max() + 1) if (which == w).any()]
        swing = float(np.abs(np.diff(values)).mean()) if len(values) > 1 else 0.0
        print(f"{folder.name:28s} {metric} by {unit}: " + " ".join(f"{m:7.1f}" for m in means)
              + f" | mean |change| between episodes {swing:.1f}")


if __name__ == "__main__":
    main()
