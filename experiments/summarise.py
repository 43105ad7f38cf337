"""Summarise a finished run into ``experiments/results/<name>/``: ``python experiments/summarise.py RUN_DIR NAME [OUT]``
(``OUT/<name>/`` instead where given).

Copies the run's ``metrics.csv``, ``learning_curve.png``, composed config and the newest evaluation (JSON and
video, if any; and ``evaluation_best.json``, the best checkpoint's, for a run with ``train.eval_every_steps``), and writes ``summary.json`` with the numbers the notes report: agent steps, episodes, wall time, agent
steps per second (wall clock, including start-up, evaluation-free), and mean return and kills over the
last 100 training episodes (with exploration noise).
"""

import csv
import json
import shutil
import sys
from pathlib import Path

import numpy as np
import yaml


def summarise(run_dir: Path) -> dict:
    with open(run_dir / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    episodes = [r for r in rows if r["kind"] == "episode"]
    last = episodes[-100:]
    # Steps and wall time from the newest checkpoint's host counters (the CSV's last row can be earlier).
    newest = max((p for p in (run_dir / "checkpoints").iterdir() if p.name.isdigit()), key=lambda p: int(p.name))
    meta = json.loads((newest / "meta" / "metadata").read_text())
    steps, wall = int(meta["env_step"]), float(meta["wall_time"])
    config = yaml.safe_load((run_dir / ".hydra" / "config.yaml").read_text())
    overrides = yaml.safe_load((run_dir / ".hydra" / "overrides.yaml").read_text()) or []
    kills = [float(r["kills"]) for r in episodes if r.get("kills") not in (None, "")]  # ViZDoom's; none elsewhere
    last_kills = kills[-100:] if len(kills) == len(episodes) else []
    summary = {
        "agent": config["agent"]["name"],
        "experiment": config["env"].get("id") or config["env"]["scenario"],
        "seed": int(config["seed"]),
        "overrides": [o for o in overrides if not o.startswith(("hydra.", "resume="))],
        "run": run_dir.name,  # the run directory's name only: no path of the machine that made it
        "agent_steps": steps,
        "episodes": len(episodes),
        "wall_time_s": round(wall, 1),
        "agent_steps_per_s": round(steps / wall, 1),
        "last_100_episodes": {"mean_return": round(float(np.mean([float(r["return"]) for r in last])), 3)},
        # which code and seeding version made each part of the run (train writes it; absent in older runs)
        "provenance": (json.loads((run_dir / "provenance.json").read_text())
                       if (run_dir / "provenance.json").exists() else None),
        "seeding": int(meta.get("seeding", 1)),
    }
    if last_kills:
        summary["last_100_episodes"]["mean_kills"] = round(float(np.mean(last_kills)), 3)
        summary["last_100_episodes"]["std_kills"] = round(float(np.std(last_kills)), 3)
        summary["first_100_episodes_mean_kills"] = round(float(np.mean(kills[:100])), 3)
    return summary


def main() -> None:
    run_dir, name = Path(sys.argv[1]), sys.argv[2]
    out = Path(sys.argv[3]) / name if len(sys.argv) > 3 else Path(__file__).parent / "results" / name
    out.mkdir(parents=True, exist_ok=True)
    summary = summarise(run_dir)
    evaluations = sorted((run_dir / "evaluation").glob("step_*.json"), key=lambda p: int(p.stem.split("_")[1]))
    if evaluations:
        evaluation = json.loads(evaluations[-1].read_text())
        summary["greedy_evaluation"] = {k: evaluation[k] for k in ("checkpoint_step", "episodes", "return", "kills", "length") if k in evaluation}
        evaluation = {k: (Path(v).name if isinstance(v, str) and v.startswith("/") else v) for k, v in evaluation.items()}
        (out / "evaluation.json").write_text(json.dumps(evaluation, indent=2) + "\n")
        for video in (evaluations[-1].with_suffix(".mp4"), evaluations[-1].with_suffix(".gif")):
            if video.exists():
                shutil.copy(video, out / f"greedy_episode{video.suffix}")
    best = sorted((run_dir / "evaluation").glob("best_step_*.json"), key=lambda p: int(p.stem.split("_")[2]))
    if best:  # train.eval_every_steps: the checkpoint its evaluations in training rated best, on evaluate's seeds
        evaluation = json.loads(best[-1].read_text())
        summary["best_checkpoint_evaluation"] = {k: evaluation[k] for k in (
            "checkpoint_step", "validation_return", "episodes", "return", "kills", "length") if k in evaluation}
        (out / "evaluation_best.json").write_text(json.dumps(evaluation, indent=2) + "\n")
    for source, target in (("metrics.csv", "metrics.csv"), ("learning_curve.png", "learning_curve.png"),
                           (".hydra/config.yaml", "config.yaml")):
        shutil.copy(run_dir / source, out / target)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
