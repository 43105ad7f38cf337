"""What a training run writes as it goes: ``metrics.csv`` and TensorBoard (:class:`MetricsLog`), the
learning curve's PNG, and the host-side diagnostics of the acting policy and the critic
(:class:`Diagnostics`) that go on the ``train`` rows."""

from __future__ import annotations

import collections
import csv
import os
import uuid
from pathlib import Path

import numpy as np

from dacan_jax.types import Batch

CSV_FIELDS = (
    "kind", "step", "wall_time", "episode", "return", "kills", "length", "updates", "critic_loss",
    "continuous_actor_loss", "discrete_actor_loss", "discrete_q_loss", "q_mean", "advantage_mean", "entropy",
    "epsilon", "alpha_discrete", "alpha_continuous", "steps_per_s",
    # added later: a metrics.csv of an earlier run gains these columns when it is resumed
    "ammo", "health", "td_target_mean", "continuous_abs_mean", "continuous_saturated_frac", "q_overestimation",
    "observed_return_mean", "engine_restarts", "skipped_updates",
    "position_x", "position_y",  # ViZDoom: where the player was when the episode ended (map units)
    "doom_skill",  # ViZDoom: the skill level the episode played (env.skill_curriculum)
    "return_std",  # eval rows (train.eval_every_steps): the greedy returns' standard deviation; return is their mean
)
# Each agent reports the ones it has (DDQN: critic_loss, q_mean, epsilon; DACAN: no epsilon; ...).
LOGGED_METRICS = ("critic_loss", "continuous_actor_loss", "discrete_actor_loss", "discrete_q_loss", "q_mean",
                  "td_target_mean", "advantage_mean", "entropy", "epsilon", "alpha_discrete", "alpha_continuous")
SATURATED = 0.99  # |a_c| above this counts as saturated (continuous_saturated_frac)
OVERESTIMATION_EPISODES, OVERESTIMATION_BATCH = 10, 256


class Diagnostics:
    """Host-side numbers of the acting policy and the critic, logged on ``train`` rows.

    - ``continuous_abs_mean`` and ``continuous_saturated_frac``: mean |a_c| and the fraction of
      |a_c| > 0.99 among the continuous actions the environment executed since the last row (after
      ``to_env_action``: DDQN's table turns and DDPG's turn, not its button values);
    - ``q_overestimation``: mean Q(s_t, a_t) of the online critic over mean G_t, the discounted
      return (the agent's gamma, rewards as stored, so scaled) actually observed from s_t, over the
      steps of the last 10 completed episodes (256 of them, drawn with their own Generator);
      ``observed_return_mean`` is that mean G_t. A timeout's G_t lacks its tail: slightly high then.
    """

    def __init__(self, agent, buffers, gamma: float, seed: int):
        self.agent, self.buffers, self.gamma = agent, buffers, gamma
        self.episodes = collections.deque(maxlen=OVERESTIMATION_EPISODES)  # (buffer, first, last) absolute
        self.rng = np.random.default_rng(seed)
        self.abs_sum, self.saturated, self.count = 0.0, 0, 0

    def on_action(self, continuous: np.ndarray) -> None:
        magnitude = np.abs(continuous)
        self.abs_sum += float(magnitude.sum())
        self.saturated += int((magnitude > SATURATED).sum())
        self.count += magnitude.size

    def on_episode_end(self, env_index: int) -> None:
        buffer = self.buffers[env_index]
        last = buffer.total - 2  # the episode's final frame took slot total - 1
        self.episodes.append((env_index, int(buffer.episode_start[last % buffer.capacity]), last))

    def row(self, state) -> dict:
        values = {}
        if self.count:
            values["continuous_abs_mean"] = self.abs_sum / self.count
            values["continuous_saturated_frac"] = self.saturated / self.count
        self.abs_sum, self.saturated, self.count = 0.0, 0, 0
        if self.agent.q_taken is None or not self.episodes:
            return values
        where, returns = [], []  # (engine, absolute slot) of each step, and its G_t
        for env_index, first, last in self.episodes:
            buffer = self.buffers[env_index]
            if first < buffer.total - buffer.capacity + buffer.frame_stack:
                continue  # overwritten since
            rewards = buffer.reward[np.arange(first, last + 1) % buffer.capacity].astype(np.float64)
            g, running = np.zeros_like(rewards), 0.0
            for t in range(len(rewards) - 1, -1, -1):  # G_t = r_t + gamma G_{t+1}
                running = rewards[t] + self.gamma * running
                g[t] = running
            where += [(env_index, a) for a in range(first, last + 1)]
            returns.append(g)
        if not where:
            return values
        pick = self.rng.integers(0, len(where), OVERESTIMATION_BATCH)  # a fixed size: one compiled q_taken
        engines = np.array([where[i][0] for i in pick])
        slots = np.array([where[i][1] for i in pick])
        parts = [self.buffers[e].gather(slots[engines == e]) for e in np.unique(engines)]
        batch = Batch(*(None if f[0] is None else np.concatenate(f) for f in zip(*parts)))
        q = float(np.mean(np.asarray(self.agent.q_taken(state, batch._replace(discount=None)))))
        g = float(np.mean(np.concatenate(returns)[pick]))
        values["observed_return_mean"] = g
        values["q_overestimation"] = q / g if abs(g) > 1e-6 else float("nan")
        return values


class MetricsLog:
    """``metrics.csv`` (appended to, so a resumed run writes on; flushed on every row) and the same
    numbers as TensorBoard scalars under ``tensorboard/`` (``tensorboard --logdir RUN_DIR``)."""

    def __init__(self, run_dir: Path, resume_step: int | None = None, wandb: dict | None = None):
        """``resume_step``: drop what was logged after that checkpoint step (a run killed after its last
        checkpoint logged steps that the resumed run replays), in the CSV and in TensorBoard.
        ``wandb``: also log to Weights & Biases, ``wandb.init``'s keywords (project, entity, group,
        config); the run's id is kept in ``RUN_DIR/wandb_run_id`` so that a resumed run goes on in
        the same W&B run (``WANDB_MODE=offline`` writes it under ``RUN_DIR/wandb/`` to sync later)."""
        from tensorboardX import SummaryWriter

        path = run_dir / "metrics.csv"
        new = not path.exists()
        rows = []
        if not new:
            with open(path, newline="") as f:
                rows = list(csv.DictReader(f))
        if not new and rows and set(rows[0]) != set(CSV_FIELDS):
            resume_step = resume_step if resume_step is not None else max(int(r["step"]) for r in rows)
        if resume_step is not None and not new:
            rows = [row for row in rows if int(row["step"]) <= resume_step]
            tmp = path.with_suffix(".csv.tmp")
            with open(tmp, "w", newline="") as f:
                writer = csv.DictWriter(f, fieldnames=CSV_FIELDS, restval="")
                writer.writeheader()
                writer.writerows(rows)
            os.replace(tmp, path)  # atomic: a crash here leaves the old file whole
        # The last 100 episodes logged so far: a resumed run's last-100 means go on from them.
        self.last_episodes = [row for row in rows if row["kind"] == "episode"][-100:]
        # The steps whose evaluation in training is logged: a resumed run redoes its restored step's if it is missing.
        self.eval_steps = {int(row["step"]) for row in rows if row["kind"] == "eval"}
        self.file = open(path, "a", newline="")
        self.writer = csv.DictWriter(self.file, fieldnames=CSV_FIELDS)
        if new:
            self.writer.writeheader()
        self.board = SummaryWriter(str(run_dir / "tensorboard"), flush_secs=30,
                                   purge_step=None if resume_step is None else resume_step + 1)
        self.wandb = None if wandb is None else start_wandb(run_dir, wandb)

    def write(self, **row) -> None:
        self.writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})
        self.file.flush()
        kind, step = row["kind"], row["step"]
        for key, value in row.items():
            if key not in ("kind", "step", "wall_time", "episode", "updates") and value is not None:
                self.board.add_scalar(f"{kind}/{key}", float(value), global_step=step)
        if self.wandb is not None:  # against agent_step: a resumed run's steps go back to its checkpoint's
            values = {f"{kind}/{k}": float(v) for k, v in row.items() if k not in ("kind", "step") and v is not None}
            self.wandb.log({"agent_step": step, **values})

    def close(self) -> None:
        self.file.close()
        self.board.close()
        if self.wandb is not None:
            self.wandb.finish()


def start_wandb(run_dir: Path, settings: dict):
    """A W&B run for ``run_dir``: a new one, or the one whose id ``RUN_DIR/wandb_run_id`` holds."""
    import wandb

    id_file = run_dir / "wandb_run_id"
    run_id = id_file.read_text().strip() if id_file.exists() else uuid.uuid4().hex[:8]
    id_file.write_text(run_id + "\n")
    run = wandb.init(id=run_id, resume="allow", dir=str(run_dir), name=run_dir.name, **settings)
    run.define_metric("agent_step")
    run.define_metric("*", step_metric="agent_step")
    return run


def plot_learning_curve(csv_path: Path, png_path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(csv_path) as f:
        every = list(csv.DictReader(f))
    rows = [r for r in every if r["kind"] == "episode"]
    evals = [r for r in every if r["kind"] == "eval"]  # train.eval_every_steps: greedy means on the validation seeds
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    if rows:
        steps = np.array([float(r["step"]) for r in rows])
        for ax, key in zip(axes, ("return", "kills")):
            values = np.array([float(r[key] or "nan") for r in rows])
            ax.plot(steps, values, ".", alpha=0.3, label="episode")
            window = min(100, len(values))
            smooth = np.convolve(values, np.ones(window) / window, mode="valid")
            ax.plot(steps[window - 1 :], smooth, label=f"mean of last {window}")
            if evals and any(r[key] for r in evals):
                ax.plot([float(r["step"]) for r in evals], [float(r[key] or "nan") for r in evals], "o-", color="black",
                        markersize=4, label="greedy, validation seeds")
            ax.set_xlabel("agent steps")
            ax.set_ylabel(key)
            ax.legend()
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(png_path, dpi=100)
    plt.close(fig)


def code_version() -> dict:
    """The code a run is made with: the git commit of the checkout ``dacan_jax`` is imported from
    (``dirty`` when tracked files differ from it), else only the package version."""
    import subprocess

    from importlib.metadata import PackageNotFoundError, version

    try:
        package = version("dacan_jax")
    except PackageNotFoundError:
        package = None
    where = Path(__file__).resolve().parent
    try:
        commit = subprocess.run(["git", "-C", str(where), "rev-parse", "HEAD"], capture_output=True, text=True,
                                timeout=10, check=True).stdout.strip()
        dirty = bool(subprocess.run(["git", "-C", str(where), "status", "--porcelain", "--untracked-files=no"],
                                    capture_output=True, text=True, timeout=10, check=True).stdout.strip())
    except (OSError, subprocess.SubprocessError):
        commit, dirty = None, None
    return {"commit": commit, "dirty": dirty, "package_version": package}


def record_provenance(run_dir: Path, seeding: int, from_step: int) -> None:
    """Append to ``RUN_DIR/provenance.json`` which code and seeding version made the run from
    agent step ``from_step`` on (one entry for a fresh run, one more for each resume)."""
    import datetime
    import json

    path = Path(run_dir) / "provenance.json"
    try:
        entries = json.loads(path.read_text())
    except (OSError, ValueError):
        entries = []
    entries.append({**code_version(), "seeding": int(seeding), "from_step": int(from_step),
                    "started": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
                    "machine": machine()})
    path.write_text(json.dumps(entries, indent=2) + "\n")


def machine() -> dict:
    """What ran the code, beside which code: the same commit and seed train bit for bit alike on one kind of CPU,
    and XLA's CPU kernels can round differently on another (a Deadly Corridor run parted from its twin at its first
    updates), so a difference between two runs can be read off here. The CPU's model name and widest vector
    instructions (Linux), its core count, JAX's version and its devices' platform."""
    import platform

    import jax

    cpu, flags = platform.processor() or None, set()
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
        cpu = next((line.split(":", 1)[1].strip() for line in lines if line.startswith("model name")), cpu)
        flags = set(next((line.split(":", 1)[1].split() for line in lines if line.startswith("flags")), []))
    except OSError:
        pass
    vector = next((isa for isa in ("avx512f", "avx2", "avx") if isa in flags), None)  # the widest XLA can use
    return {"cpu": cpu, "vector_isa": vector, "cores": os.cpu_count(), "jax": jax.__version__,
            "platform": jax.default_backend()}
