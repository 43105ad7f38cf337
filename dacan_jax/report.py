"""Aggregate runs over seeds: ``python -m dacan_jax.report RUNS... [--out DIR] [--group-by agent|config]``.

``--status`` prints instead where each run stands (a grid's progress): its newest checkpoint against
its budget, its episodes and the mean of its last 100, when its log was last written, and whether it
is finished, running, stopped or not started; it writes nothing and evaluates nothing.

``--group-by name`` groups result folders named ``<arm>_seed<N>`` by ``<arm>`` (the ``*_paper`` presets
run under their agent's name, so ``agent`` would put ``dacan_paper`` with ``dacan``).

RUNS are run directories (``runs/...``, written by ``dacan_jax.train``) or result folders
(``experiments/results/...``, written by ``experiments/summarise.py``), or globs of them. Runs are
grouped by (experiment, agent), or with ``--group-by config`` by (experiment, agent, composed agent and
environment config other than the seed; a key a run lacks, saved before the field existed, matches any
value), each such group named by the values in which it differs from the other groups of its
experiment and agent (so runs made before a default changed are told apart).
For each group the report gives

- learning curves: the mean over seeds of each run's mean of the last 100 training episodes, against
  episodes (the thesis's axis) and against agent steps, with a 95% band (Student's t over seeds; with
  fewer than 3 seeds, the seeds' range); kills on Defend The Center, the return elsewhere;
- the final greedy evaluation of each seed (the newest ``evaluation/step_*.json``; a run directory
  without one is evaluated first, ``--episodes`` greedy episodes, unless ``--no-evaluate``) and the
  mean of its last 100 training episodes, and over seeds of each: the mean, the interquartile mean
  (IQM) and their 95% percentile-bootstrap intervals from rliable (:mod:`dacan_jax.stats`), and the
  95% t-interval of the mean beside them, since a bootstrap over fewer than 5 seeds covers less than
  it says (marked in the table);
- each group against ``--reference`` (DACAN's defaults) of its experiment: the difference of the means
  with Welch's t-test and an exact permutation test (scipy), their p-values printed;

and writes ``report.md`` (the tables), ``report.json`` and ``learning_curves_<experiment>.png`` to ``--out``.
"""

from __future__ import annotations

import argparse
import csv
import glob
import json
import re
import subprocess
import sys
import time
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from dacan_jax.stats import MIN_SEEDS_FOR_BOOTSTRAP, compare, summary, t_interval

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
    episode_budget: int | None = None  # train.total_episodes of its config (None: steps only)


def flatten(node, prefix: str = "") -> list[tuple[str, str]]:
    if isinstance(node, dict):
        return [item for key, value in node.items() for item in flatten(value, f"{prefix}{key}.")]
    return [(prefix[:-1], json.dumps(node))]


def with_earlier_values(agent: dict) -> dict:
    """The agent's config with the values that a run saved before a field existed used for it
    (``dacan_jax.config.VALUES_BEFORE_THE_FIELD``: one-step targets, no trunk, one head), as the trainer
    restores it; so such a run is grouped by what it ran, not with any value of the missing key."""
    import dataclasses

    from dacan_jax.agents import REGISTRY
    from dacan_jax.config import VALUES_BEFORE_THE_FIELD

    if agent.get("name") not in REGISTRY:
        return agent
    fields = {f.name for f in dataclasses.fields(REGISTRY[agent["name"]][1])}
    return {**{k: v for k, v in VALUES_BEFORE_THE_FIELD.items() if k in fields and k not in agent}, **agent}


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
    experiment = config["env"].get("id") or config["env"]["scenario"]  # a gymnasium id (Platform) or the scenario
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
               tuple(sorted(flatten({"agent": with_earlier_values(config["agent"]), "env": config["env"]}))),
               config.get("train", {}).get("total_steps"), float(speeds[-1]) if speeds else None,
               config.get("train", {}).get("total_episodes"))


def trailing_mean_curve(steps: np.ndarray, values: np.ndarray, grid: np.ndarray, window: int = 100) -> np.ndarray:
    """At each grid step, the mean of the last ``window`` episodes that ended by then (NaN before any)."""
    out = np.full(grid.shape, np.nan)
    ends = np.searchsorted(steps, grid, side="right")
    for i, end in enumerate(ends):
        if end:
            out[i] = values[max(0, end - window):end].mean()
    return out


def group_runs(runs: list[Run], by: str) -> dict[tuple, list[Run]]:
    """Runs by (experiment, agent), or by (experiment, agent, what sets the config apart) for ``config``.
    Two runs share a group when they agree on every key both have: a run saved before a field existed
    lacks that key. A group is named by its values that not every group shares."""
    by_agent = defaultdict(list)
    for run in runs:
        by_agent[(run.experiment, run.agent)].append(run)
    if by == "agent":
        return dict(by_agent)
    if by == "name":  # result folders named <arm>_seed<N> (experiments/fig3.sh): one group per arm
        by_name = defaultdict(list)
        for run in runs:
            by_name[(run.experiment, re.sub(r"_seed\d+$", "", run.path.name))].append(run)
        # The overrides every run of an arm shares (agent.multipass=true) name its config.
        named = {}
        for key, group in by_name.items():
            shared = sorted(set.intersection(*(set(run.overrides) for run in group)))
            named[key + ((" ".join(shared),) if shared else ())] = group
        return named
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


def episode_curve(values: np.ndarray, grid: np.ndarray, window: int = 100) -> np.ndarray:
    """At each episode number of ``grid`` (from 1), the mean of that episode and the ``window`` - 1 before it."""
    return np.array([values[max(0, k - window):k].mean() for k in grid])


def band(curves: np.ndarray) -> tuple[np.ndarray, np.ndarray, str]:
    """The 95% t-interval over seeds (rows); with fewer than 3 seeds their range, since Student's t with one
    degree of freedom spans +-12.7 standard errors and says less than the two seeds themselves."""
    if len(curves) >= 3:
        low, high = t_interval(curves)
        return low, high, "95% t-interval"
    return curves.min(0), curves.max(0), "range of the seeds" if len(curves) == 2 else "none"


def summarise_group(runs: list[Run], points: int = 50) -> dict:
    runs = sorted(runs, key=lambda r: r.seed)
    last = min(int(r.steps[-1]) for r in runs if len(r.steps))
    grid = np.linspace(last / points, last, points).round().astype(int)
    curves = np.stack([trailing_mean_curve(r.steps, r.metric, grid) for r in runs])
    low, high, how = band(curves)
    episodes = min(len(r.metric) for r in runs)
    episode_grid = np.unique(np.linspace(max(1, episodes / points), episodes, points).round().astype(int))
    by_episode = np.stack([episode_curve(r.metric, episode_grid) for r in runs])
    e_low, e_high, e_how = band(by_episode)
    greedy = np.array([r.greedy for r in runs if r.greedy is not None])
    training = np.array([float(r.metric[-100:].mean()) for r in runs])
    out = {
        "seeds": [r.seed for r in runs],
        "runs": [r.path.name for r in runs],
        "agent_steps": [r.agent_steps for r in runs],
        "episodes": [int(len(r.metric)) for r in runs],
        "curve": {"steps": grid.tolist(), "mean": curves.mean(0).tolist(), "low": low.tolist(), "high": high.tolist(),
                  "band": how, "per_seed": curves.tolist()},
        "curve_by_episode": {"episodes": episode_grid.tolist(), "mean": by_episode.mean(0).tolist(),
                             "low": e_low.tolist(), "high": e_high.tolist(), "band": e_how,
                             "per_seed": by_episode.tolist()},
        "training_last_100": training.tolist(),
        "training_last_100_stats": summary(training),
        "greedy_per_seed": [r.greedy for r in runs],
    }
    if len(greedy):
        out["greedy"] = summary(greedy)
    return out


def comparisons(groups: dict, reference: str) -> list[dict]:
    """Each group against the ``reference`` agent's group (its defaults) of the same experiment: greedy scores
    and the last 100 training episodes, by Welch's t and a permutation test (:func:`dacan_jax.stats.compare`)."""
    rows = []
    for key, s in groups.items():
        ref = next((k for k in groups if k[0] == key[0] and k[1] == reference and not "".join(k[2:])), None)
        if ref is None or ref == key:
            continue
        r = groups[ref]
        row = {"experiment": key[0], "a": " ".join(ref[1:]).strip(), "b": " ".join(key[1:]).strip(),
               "training_last_100": compare(r["training_last_100"], s["training_last_100"])}
        a = [g for g in r["greedy_per_seed"] if g is not None]
        b = [g for g in s["greedy_per_seed"] if g is not None]
        if a and b:
            row["greedy"] = compare(a, b)
        rows.append(row)
    return rows


def plot(groups: dict, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    for experiment in sorted({key[0] for key in groups}):
        fig, axes = plt.subplots(1, 2, figsize=(13, 4.8), sharey=True)
        for key, s in groups.items():
            if key[0] != experiment:
                continue
            n = len(s["seeds"])
            label = " ".join(key[1:]).strip() + f" ({n} seed{'s' if n > 1 else ''}; band: {s['curve']['band']})"
            for ax, curve, x in ((axes[0], s["curve_by_episode"], "episodes"), (axes[1], s["curve"], "steps")):
                line, = ax.plot(curve[x], curve["mean"], label=label)
                ax.fill_between(curve[x], curve["low"], curve["high"], alpha=0.2, color=line.get_color())
        axes[0].set_xlabel("episodes (the thesis's axis)")
        axes[1].set_xlabel("agent steps")
        axes[0].set_ylabel(f"{metric_name(experiment)}, mean of the last 100 training episodes")
        fig.suptitle(f"{experiment}: mean over seeds")
        axes[1].legend(fontsize=6)
        fig.tight_layout()
        path = out / f"learning_curves_{re.sub(r'[^A-Za-z0-9_.-]+', '_', experiment)}.png"  # gym_platform_Platform-v0
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


def interval(pair) -> str:
    return f"[{pair[0]:.2f}, {pair[1]:.2f}]"


def stats_cells(st: dict | None) -> str:
    """mean [bootstrap] [t] | IQM [bootstrap] as table cells; a bootstrap over too few seeds is starred."""
    if not st:
        return "- | -"
    star = "" if st["bootstrap_reliable"] else "*"
    return (f"{st['mean']:.2f} {interval(st['mean_bootstrap95'])}{star} t {interval(st['mean_t95'])} | "
            f"{st['iqm']:.2f} {interval(st['iqm_bootstrap95'])}{star}")


def p_value(x: float) -> str:
    return "-" if np.isnan(x) else f"{x:.3f}"


def markdown(groups: dict, reference: str = "dacan") -> str:
    lines = ["| experiment | agent | config | seeds | agent steps | episodes | greedy per seed | greedy mean "
             "[bootstrap 95%] t [t 95%] | greedy IQM [bootstrap 95%] | training last 100, per seed | training mean "
             "[bootstrap 95%] t [t 95%] | training IQM [bootstrap 95%] |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    few = False
    for key, s in groups.items():
        overrides = key[2] if len(key) > 2 else ""  # what sets this group apart
        per_seed = ", ".join("-" if g is None else f"{g:.2f}" for g in s["greedy_per_seed"])
        training = ", ".join(f"{t:.2f}" for t in s["training_last_100"])
        few = few or len(s["seeds"]) < MIN_SEEDS_FOR_BOOTSTRAP
        steps = "/".join(f"{x:,}" for x in sorted(set(s["agent_steps"])))
        episodes = "/".join(f"{x:,}" for x in sorted(set(s["episodes"])))
        lines.append(f"| {key[0]} | {key[1]} | {overrides or '(defaults)'} | {len(s['seeds'])} | {steps} | {episodes} | "
                     f"{per_seed} | {stats_cells(s.get('greedy'))} | {training} | "
                     f"{stats_cells(s['training_last_100_stats'])} |")
    if few:
        lines += ["", f"\\* fewer than {MIN_SEEDS_FOR_BOOTSTRAP} seeds: a percentile bootstrap over n seeds resamples only "
                  "those n scores, so its interval lies within their range (for 3 seeds it is the range, whose coverage "
                  "is about 75%, not 95%; for 2, about 50%). Read the t-interval beside it."]
    rows = comparisons(groups, reference)
    if rows:
        lines += ["", f"Each group against {reference} (defaults) of its experiment: difference of the means "
                  f"({reference} minus the other), Welch's t-test and an exact two-sided permutation test of the "
                  "difference of means (scipy).", "",
                  "| experiment | against | greedy difference | Welch p | permutation p | training difference | Welch p "
                  "| permutation p |", "|---|---|---|---|---|---|---|---|"]
        for row in rows:
            g, t = row.get("greedy"), row["training_last_100"]
            greedy = (f"{g['difference']:+.2f} | {p_value(g['welch_p'])} | {p_value(g['permutation_p'])}" if g
                      else "- | - | -")
            lines.append(f"| {row['experiment']} | {row['b']} | {greedy} | {t['difference']:+.2f} | "
                         f"{p_value(t['welch_p'])} | {p_value(t['permutation_p'])} |")
    return "\n".join(lines) + "\n"


RUNNING_WITHIN_S = 600  # a run whose log was written this recently counts as running


def saved_counters(path: Path, step: int) -> dict:
    """The host counters of a run directory's checkpoint ``step`` (JSON; {} where there are none)."""
    try:
        return json.loads((path / "checkpoints" / str(step) / "meta" / "metadata").read_text())
    except (OSError, ValueError):
        return {}


def status(paths: list[Path], now: float | None = None) -> str:
    """A markdown table of where each run stands (``--status``)."""
    now = time.time() if now is None else now
    lines = ["| run | agent | seed | checkpoint / budget | episodes (/ budget) | last 100 | log written | state |",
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
        episodes = f"{len(run.steps):,}"
        if run.episode_budget:
            episodes += f" / {run.episode_budget:,}"
        if (path / "summary.json").exists() and not (path / "checkpoints").is_dir():
            saved_episodes = len(run.steps)
        else:
            saved_episodes = saved_counters(path, saved).get("episodes", 0)
        if (run.budget and saved >= run.budget) or (run.episode_budget and saved_episodes >= run.episode_budget):
            state = "finished"
        elif age < RUNNING_WITHIN_S:
            state = "running"
            if run.speed and run.budget:
                done = int(run.steps[-1]) if len(run.steps) else saved
                left = run.budget - done
                if run.episode_budget and len(run.steps):  # at the steps an episode has taken so far
                    left = min(left, (run.episode_budget - len(run.steps)) * done / len(run.steps))
                state += f", {run.speed:.0f} steps/s, {max(left, 0) / run.speed / 3600:.1f} h left"
        else:
            state = f"stopped (resumes from {saved:,})" if saved else "stopped (no checkpoint: starts over)"
        ago = f"{age / 60:.0f} min ago" if age < 7200 else f"{age / 3600:.1f} h ago"
        lines.append(f"| {path.name} | {run.agent} | {run.seed} | {saved:,} / {budget} | {episodes} | "
                     f"{last} | {ago} | {state} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m dacan_jax.report", description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="run directories or result folders, or globs of them")
    parser.add_argument("--out", default="report", help="directory for report.md, report.json and the figures")
    parser.add_argument("--group-by", choices=("agent", "config", "name"), default="agent",
                        help="name: by the folder's name without its _seed<N> (a preset's runs carry their agent's name)")
    parser.add_argument("--episodes", type=int, default=20, help="greedy episodes for a run without an evaluation")
    parser.add_argument("--reference", default="dacan", help="the agent every other group is tested against")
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
    table = markdown(groups, args.reference)
    (out / "report.md").write_text(table)
    report = {" | ".join(k): v for k, v in groups.items()}
    report["comparisons"] = comparisons(groups, args.reference)
    (out / "report.json").write_text(json.dumps(report, indent=1) + "\n")
    figures = plot(groups, out)
    print(table, end="")
    print("wrote " + ", ".join(str(p) for p in [out / "report.md", out / "report.json", *figures]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
