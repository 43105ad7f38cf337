"""Aggregate runs over seeds: ``python -m dacan_jax.report RUNS... [--out DIR] [--group-by agent|config]``.

``--status`` prints instead where each run stands (a grid's progress): its newest checkpoint against
its budget, its episodes and the mean of its last 100, when its log was last written, and whether it
is finished, running, stopped or not started; it writes nothing and evaluates nothing.

RUNS are run directories (``runs/...``, written by ``dacan_jax.train``) or result folders
(``experiments/results/...``, written by ``experiments/summarise.py``), or globs of them. Runs are
grouped by (experiment, agent), or with ``--group-by config`` by (experiment, agent, composed agent and
environment config other than the seed; a key a run lacks, saved before the field existed, matches any
value), each such group named by the values in which it differs from the other groups of its
experiment and agent (so runs made before a default changed are told apart).
For each group the report gives

- learning curves: the mean over seeds of each run's mean of the last 100 training episodes, on a
  common grid of agent steps, with a 95% confidence band (Student's t over seeds; with fewer than 3
  seeds, the seeds' range); kills on Defend The Center, the return elsewhere;
- the final greedy evaluation of each seed (the newest ``evaluation/step_*.json``; a run directory
  without one is evaluated first, ``--episodes`` greedy episodes, unless ``--no-evaluate``), and over
  seeds their mean, interquartile mean (IQM, Agarwal et al. 2021) and 95% percentile-bootstrap
  confidence intervals of both (10,000 resamples of the seeds; with a single task the stratified
  bootstrap is this one);

and writes ``report.md`` (the table), ``report.json`` and ``learning_curves_<experiment>.png`` to ``--out``.
"""

from __future__ import annotations

import argparse
import csv
import glob
import json
import subprocess
import sys
import time
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

IGNORED_OVERRIDES = ("seed=", "hydra.", "resume=", "experiment=", "agent=", "train.total_steps=")


@dataclass
class Run:
    path: Path
    experiment: str
    agent: str
    seed: int
    overrides: list[str]
    steps: np.ndarray  # agent step at each episode's end
    metric: np.ndarray  # kills (Defend The Center) or return, per episode
    greedy: float | None  # the final greedy evaluation's mean of the same metric
    greedy_step: int | None = None
    agent_steps: int = 0  # the run's budget reached: its newest checkpoint's step
    settings: tuple = ()  # (key, value) of the composed agent and env config, flattened
    budget: int | None = None  # train.total_steps of its config
    speed: float | None = None  # agent steps/s on its newest train row


def flatten(node, prefix: str = "") -> list[tuple[str, str]]:
    if isinstance(node, dict):
        return [item for key, value in node.items() for item in flatten(value, f"{prefix}{key}.")]
    return [(prefix[:-1], json.dumps(node))]


def metric_name(experiment: str) -> str:
    return "kills" if experiment == "defend_the_center" else "return"


def newest_evaluation(path: Path) -> dict | None:
    evaluations = sorted((path / "evaluation").glob("step_*.json"), key=lambda p: int(p.stem.split("_")[1]))
    if evaluations:
        return json.loads(evaluations[-1].read_text())
    if (path / "evaluation.json").exists():
        return json.loads((path / "evaluation.json").read_text())
    return None


def saved_steps(path: Path) -> list[int]:
    """The steps of a run directory's checkpoints, oldest first (none in a result folder)."""
    folder = path / "checkpoints"
    return sorted(int(p.name) for p in folder.iterdir() if p.name.isdigit()) if folder.is_dir() else []


def load_run(path: Path, evaluate: bool, episodes: int) -> Run:
    config_path = path / ".hydra" / "config.yaml" if (path / ".hydra").is_dir() else path / "config.yaml"
    if not config_path.exists() or not (path / "metrics.csv").exists():
        raise ValueError(f"{path} is neither a run directory nor a result folder (no config.yaml or metrics.csv)")
    config = yaml.safe_load(config_path.read_text())
    if (path / ".hydra" / "overrides.yaml").exists():
        overrides = yaml.safe_load((path / ".hydra" / "overrides.yaml").read_text()) or []
    elif (path / "summary.json").exists():
        overrides = json.loads((path / "summary.json").read_text()).get("overrides", [])
    else:
        overrides = []
    experiment = config["env"]["scenario"]
    name = metric_name(experiment)
    with open(path / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    episodes_rows = [r for r in rows if r["kind"] == "episode"]
    speeds = [r["steps_per_s"] for r in rows if r["kind"] == "train" and r.get("steps_per_s")]
    if (path / "summary.json").exists():
        agent_steps = int(json.loads((path / "summary.json").read_text())["agent_steps"])
    else:
        checkpoints = saved_steps(path)
        agent_steps = checkpoints[-1] if checkpoints else (int(episodes_rows[-1]["step"]) if episodes_rows else 0)
    evaluation = newest_evaluation(path)
    if evaluation is None and evaluate and (path / "checkpoints").is_dir():
        subprocess.run([sys.executable, "-m", "dacan_jax.evaluate", f"run={path}", f"episodes={episodes}"], check=True)
        evaluation = newest_evaluation(path)
    return Run(path, experiment, config["agent"]["name"], int(config["seed"]),
               sorted(o for o in overrides if not o.startswith(IGNORED_OVERRIDES)),
               np.array([int(r["step"]) for r in episodes_rows]), np.array([float(r[name]) for r in episodes_rows]),
               None if evaluation is None else float(evaluation[name]["mean"]),
               None if evaluation is None else int(evaluation.get("checkpoint_step", 0)), agent_steps,
               tuple(sorted(flatten({"agent": config["agent"], "env": config["env"]}))),
               config.get("train", {}).get("total_steps"), float(speeds[-1]) if speeds else None)


def trailing_mean_curve(steps: np.ndarray, values: np.ndarray, grid: np.ndarray, window: int = 100) -> np.ndarray:
    """At each grid step, the mean of the last ``window`` episodes that ended by then (NaN before any)."""
    out = np.full(grid.shape, np.nan)
    ends = np.searchsorted(steps, grid, side="right")
    for i, end in enumerate(ends):
        if end:
            out[i] = values[max(0, end - window):end].mean()
    return out


def t_interval(samples: np.ndarray, axis: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of the 95% Student-t interval of the mean along ``axis``; the mean itself for one sample."""
    from scipy import stats

    n = samples.shape[axis]
    mean = samples.mean(axis=axis)
    if n < 2:
        return mean, mean
    half = stats.t.ppf(0.975, n - 1) * samples.std(axis=axis, ddof=1) / np.sqrt(n)
    return mean - half, mean + half


def iqm(scores: np.ndarray) -> float:
    """Interquartile mean: the mean of the middle 50% of the scores, the ends weighted by the fraction
    of them inside the quartiles (as scipy's trimmed mean over a continuous quantile range)."""
    scores = np.sort(np.asarray(scores, dtype=np.float64))
    n = len(scores)
    # Each score covers [i/n, (i+1)/n) of the distribution; weight it by its overlap with [0.25, 0.75).
    lo, hi = np.arange(n) / n, np.arange(1, n + 1) / n
    weights = np.clip(np.minimum(hi, 0.75) - np.maximum(lo, 0.25), 0.0, None)
    return float(np.sum(weights * scores) / np.sum(weights))


def bootstrap_ci(scores: np.ndarray, statistic, resamples: int = 10_000, seed: int = 0) -> tuple[float, float]:
    """95% percentile-bootstrap interval of ``statistic`` over resampled scores (seeds)."""
    scores = np.asarray(scores, dtype=np.float64)
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, len(scores), (resamples, len(scores)))
    values = np.array([statistic(scores[d]) for d in draws])
    low, high = np.percentile(values, [2.5, 97.5])
    return float(low), float(high)


def group_runs(runs: list[Run], by: str) -> dict[tuple, list[Run]]:
    """Runs by (experiment, agent), or by (experiment, agent, what sets the config apart) for ``config``.
    Two runs share a group when they agree on every key both have: a run saved before a field existed
    lacks that key. A group is named by its values that not every group shares."""
    by_agent = defaultdict(list)
    for run in runs:
        by_agent[(run.experiment, run.agent)].append(run)
    if by == "agent":
        return dict(by_agent)
    named = {}
    for key, group in by_agent.items():
        configs: list[tuple[dict, list[Run]]] = []
        for run in group:
            settings = dict(run.settings)
            for known, members in configs:
                if all(known[k] == v for k, v in settings.items() if k in known):
                    known.update(settings)
                    members.append(run)
                    break
            else:
                configs.append((settings, [run]))
        values = defaultdict(set)  # key -> the values the groups that have it hold
        for known, _ in configs:
            for k, v in known.items():
                values[k].add(v)
        for known, members in configs:
            label = " ".join(f"{k}={json.loads(v)}" for k, v in sorted(known.items()) if len(values[k]) > 1)
            named[key + (label,)] = members
    return named


def summarise_group(runs: list[Run], points: int = 50) -> dict:
    runs = sorted(runs, key=lambda r: r.seed)
    last = min(int(r.steps[-1]) for r in runs if len(r.steps))
    grid = np.linspace(last / points, last, points).round().astype(int)
    curves = np.stack([trailing_mean_curve(r.steps, r.metric, grid) for r in runs])
    # Student's t with one degree of freedom spans +-12.7 standard errors: with two seeds the band is
    # their range instead, which says more.
    low, high = t_interval(curves) if len(runs) >= 3 else (curves.min(0), curves.max(0))
    greedy = np.array([r.greedy for r in runs if r.greedy is not None])
    out = {
        "seeds": [r.seed for r in runs],
        "runs": [r.path.name for r in runs],
        "agent_steps": [r.agent_steps for r in runs],
        "curve": {"steps": grid.tolist(), "mean": curves.mean(0).tolist(), "low": low.tolist(), "high": high.tolist(),
                  "band": "95% t-interval" if len(runs) >= 3 else "range of the seeds", "per_seed": curves.tolist()},
        "training_last_100": [float(r.metric[-100:].mean()) for r in runs],
        "greedy_per_seed": [r.greedy for r in runs],
    }
    if len(greedy):
        out["greedy"] = {"mean": float(greedy.mean()), "iqm": iqm(greedy),
                         "mean_ci95": bootstrap_ci(greedy, np.mean), "iqm_ci95": bootstrap_ci(greedy, iqm)}
    return out


def plot(groups: dict, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    for experiment in sorted({key[0] for key in groups}):
        fig, ax = plt.subplots(figsize=(8, 4.5))
        for key, summary in groups.items():
            if key[0] != experiment:
                continue
            curve = summary["curve"]
            label = " ".join(key[1:]).strip() + f" ({len(summary['seeds'])} seeds)"
            line, = ax.plot(curve["steps"], curve["mean"], label=label + f", band: {curve['band']}")
            ax.fill_between(curve["steps"], curve["low"], curve["high"], alpha=0.2, color=line.get_color())
        ax.set_xlabel("agent steps")
        ax.set_ylabel(f"{metric_name(experiment)}, mean of the last 100 training episodes")
        ax.set_title(f"{experiment}: mean over seeds")
        ax.legend(fontsize=6)
        fig.tight_layout()
        path = out / f"learning_curves_{experiment}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


def markdown(groups: dict) -> str:
    lines = ["| experiment | agent | config | seeds | agent steps | greedy per seed | greedy mean [95% CI] | "
             "greedy IQM [95% CI] | training, last 100 (mean over seeds) |", "|---|---|---|---|---|---|---|---|---|"]
    for key, s in groups.items():
        overrides = key[2] if len(key) > 2 else ""  # what sets this group apart
        per_seed = ", ".join("-" if g is None else f"{g:.2f}" for g in s["greedy_per_seed"])
        g = s.get("greedy")
        mean = f"{g['mean']:.2f} [{g['mean_ci95'][0]:.2f}, {g['mean_ci95'][1]:.2f}]" if g else "-"
        iq = f"{g['iqm']:.2f} [{g['iqm_ci95'][0]:.2f}, {g['iqm_ci95'][1]:.2f}]" if g else "-"
        steps = "/".join(f"{x:,}" for x in sorted(set(s["agent_steps"])))
        lines.append(f"| {key[0]} | {key[1]} | {overrides or '(defaults)'} | {len(s['seeds'])} | {steps} | {per_seed} | "
                     f"{mean} | {iq} | {np.mean(s['training_last_100']):.2f} |")
    return "\n".join(lines) + "\n"


RUNNING_WITHIN_S = 600  # a run whose log was written this recently counts as running


def status(paths: list[Path], now: float | None = None) -> str:
    """A markdown table of where each run stands (``--status``)."""
    now = time.time() if now is None else now
    lines = ["| run | agent | seed | checkpoint / budget | episodes | last 100 | log written | state |",
             "|---|---|---|---|---|---|---|---|"]

    for path in paths:
        try:
            run = load_run(path, evaluate=False, episodes=0)
        except ValueError:  # a job's folder made before its first episode, or that never started
            lines.append(f"| {path.name} | | | | 0 | | | not started |")
            continue
        metric = metric_name(run.experiment)
        last = f"{metric} {run.metric[-100:].mean():.2f}" if len(run.metric) else "-"
        age = now - (path / "metrics.csv").stat().st_mtime
        budget = f"{run.budget:,}" if run.budget else "?"
        if (path / "summary.json").exists() and not (path / "checkpoints").is_dir():
            saved = run.agent_steps  # a result folder: the steps its summary gives
        else:
            saved = (saved_steps(path) or [0])[-1]  # what a resume starts from
        if run.budget and saved >= run.budget:
            state = "finished"
        elif age < RUNNING_WITHIN_S:
            state = "running"
            if run.speed and run.budget:
                done = int(run.steps[-1]) if len(run.steps) else saved
                state += f", {run.speed:.0f} steps/s, {(run.budget - done) / run.speed / 3600:.1f} h left"
        else:
            state = f"stopped (resumes from {saved:,})" if saved else "stopped (no checkpoint: starts over)"
        ago = f"{age / 60:.0f} min ago" if age < 7200 else f"{age / 3600:.1f} h ago"
        lines.append(f"| {path.name} | {run.agent} | {run.seed} | {saved:,} / {budget} | {len(run.steps):,} | "
                     f"{last} | {ago} | {state} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m dacan_jax.report", description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="run directories or result folders, or globs of them")
    parser.add_argument("--out", default="report", help="directory for report.md, report.json and the figures")
    parser.add_argument("--group-by", choices=("agent", "config"), default="agent")
    parser.add_argument("--episodes", type=int, default=20, help="greedy episodes for a run without an evaluation")
    parser.add_argument("--no-evaluate", action="store_true", help="never run an evaluation")
    parser.add_argument("--status", action="store_true",
                        help="print where each run stands (checkpoint, budget, state) and nothing else")
    args = parser.parse_args(argv)
    paths, matched = [], set()
    for pattern in args.runs:  # a sweep's glob matches its multirun.yaml and stop_requested too: files are left out
        matches = [Path(m) for m in sorted(glob.glob(pattern)) if Path(m).is_dir()] if glob.has_magic(pattern) else []
        paths += matches or [Path(pattern)]
        matched.update(matches)
    if args.status:
        missing = [p for p in paths if not p.is_dir()]
        if missing:
            print(f"error: no such run directory: {missing[0]}", file=sys.stderr)
            return 2
        print(status(paths), end="")
        return 0
    for path in [p for p in paths if p in matched and not (p / "metrics.csv").exists()]:
        print(f"note: leaving out {path}: no metrics.csv (a job not started)", file=sys.stderr)
        paths.remove(path)
    try:
        runs = [load_run(p, not args.no_evaluate, args.episodes) for p in paths]
    except (ValueError, OSError, KeyError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    groups = {key: summarise_group(group) for key, group in group_runs(runs, args.group_by).items()}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    table = markdown(groups)
    (out / "report.md").write_text(table)
    (out / "report.json").write_text(json.dumps({" | ".join(k): v for k, v in groups.items()}, indent=1) + "\n")
    figures = plot(groups, out)
    print(table, end="")
    print("wrote " + ", ".join(str(p) for p in [out / "report.md", out / "report.json", *figures]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
