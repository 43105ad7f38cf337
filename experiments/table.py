"""The ablation table: ``python experiments/table.py results/GLOB...`` prints one markdown row per
configuration (the result folder's name without its ``_seedN`` suffix) with the mean and the sample std
(ddof 1; "-" for one seed) over seeds of the greedy kills and return, the last 100 training episodes' kills, wall time and agent
steps per second, from each folder's ``summary.json``. ``python experiments/table.py --runs results/GLOB...`` prints one row
per run instead: its training episodes, wall time, greedy return (mean ± std over its 20 episodes), greedy kills and
episode length, and the mean return of its last 100 training episodes. ``--best`` prints, for each run evaluated in
training (``train.eval_every_steps``), its last checkpoint's greedy return beside the one its evaluations rated best:
that checkpoint's step, its validation mean (the seeds the training played) and its greedy return on evaluate's seeds."""

import json
import re
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np


def mean_std(values: list[float]) -> str:
    """The mean and the sample standard deviation over seeds (ddof 1: with n seeds, n - 1 degrees of freedom)."""
    if len(values) < 2:
        return f"{np.mean(values):.2f} ± -"
    return f"{np.mean(values):.2f} ± {np.std(values, ddof=1):.2f}"


def summaries(paths: list[str]):
    """(folder, summary) for each folder that holds a summary.json, in the order given."""
    for path in paths:
        summary_path = Path(path) / "summary.json"
        if summary_path.exists():
            yield Path(path), json.loads(summary_path.read_text())


def runs_table(paths: list[str]) -> None:
    """One row per run folder with a summary.json, in the order given."""
    print("| run | episodes | wall time (s) | greedy return (mean ± std) | greedy kills | greedy episode length "
          "| training return, last 100 episodes |")
    print("|---|---|---|---|---|---|---|")
    for _, s in summaries(paths):
        greedy = s.get("greedy_evaluation")
        evaluated = (f"{greedy['return']['mean']:.2f} ± {greedy['return']['std']:.2f} | {greedy['kills']['mean']:.2f} "
                     f"| {greedy['length']['mean']:.1f}") if greedy else "- | - | -"
        print(f"| `{s['run']}` | {s['episodes']:,} | {s['wall_time_s']:,.0f} | {evaluated} "
              f"| {s['last_100_episodes']['mean_return']:.1f} |")


def best_table(paths: list[str]) -> None:
    """One row per run folder whose summary.json has a best_checkpoint_evaluation, in the order given."""
    print("| run | last checkpoint | greedy return (mean ± std) | greedy kills | best checkpoint | validation return "
          "| its greedy return (mean ± std) | its greedy kills |")
    print("|---|---|---|---|---|---|---|---|")
    for _, s in summaries(paths):
        last, best = s.get("greedy_evaluation"), s.get("best_checkpoint_evaluation")
        if not (last and best):
            continue
        print(f"| `{s['run']}` | {last['checkpoint_step']:,} | {last['return']['mean']:.2f} ± {last['return']['std']:.2f} "
              f"| {last['kills']['mean']:.2f} | {best['checkpoint_step']:,} | {best['validation_return']:.2f} "
              f"| {best['return']['mean']:.2f} ± {best['return']['std']:.2f} | {best['kills']['mean']:.2f} |")


def main(paths: list[str]) -> None:
    if paths[:1] == ["--runs"]:
        return runs_table(paths[1:])
    if paths[:1] == ["--best"]:
        return best_table(paths[1:])
    groups = defaultdict(list)
    for folder, s in summaries(paths):
        groups[re.sub(r"_seed\d+$", "", folder.name)].append(s)
    print("| configuration | seeds | agent steps | greedy kills (20 ep.), mean ± sample std over seeds | per seed | greedy return "
          "| kills, last 100 training episodes | wall time per run (s) | agent steps/s |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, runs in groups.items():
        runs.sort(key=lambda s: s["seed"])
        greedy = [s["greedy_evaluation"]["kills"]["mean"] for s in runs if "greedy_evaluation" in s]
        returns = [s["greedy_evaluation"]["return"]["mean"] for s in runs if "greedy_evaluation" in s]
        train = [s["last_100_episodes"]["mean_kills"] for s in runs]
        wall = [s["wall_time_s"] for s in runs]
        rate = [s["agent_steps_per_s"] for s in runs]
        steps = sorted({s["agent_steps"] for s in runs})
        per_seed = ", ".join(f"s{s['seed']}: {s['greedy_evaluation']['kills']['mean']:.2f}" for s in runs
                             if "greedy_evaluation" in s)
        print(f"| {name} | {len(runs)} | {'/'.join(f'{x:,}' for x in steps)} | {mean_std(greedy)} "
              f"| {per_seed} | {mean_std(returns)} | {mean_std(train)} | {np.mean(wall):,.0f} | {np.mean(rate):.1f} |")


if __name__ == "__main__":
    main(sys.argv[1:])
