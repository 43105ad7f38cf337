"""Evaluate a trained run: ``python -m dacan_jax.evaluate run=RUN_DIR episodes=N [video=true]``, or a policy
file: ``python -m dacan_jax.evaluate policy=NAME episodes=N [video=true] [out=DIR]``.

Plays ``episodes`` episodes with the greedy policy (argmax discrete action, continuous actions
without noise) from the newest checkpoint of the run, from ``checkpoint=STEP``, or from ``checkpoint=best`` (the
checkpoint that the run's evaluations in training rated highest, ``RUN_DIR/best/``, with ``train.eval_every_steps``);
prints mean, std, min and max of return and kills and writes them to ``RUN_DIR/evaluation/step_<STEP>.json``
(``best_step_<STEP>.json`` for the best).
``video=true`` also writes the first episode, from the engine's own screen, to
``RUN_DIR/evaluation/step_<STEP>.mp4`` (a ``.gif`` with ``video_format=gif``). ``doom_skill=K`` plays the episodes
at Doom's skill K (1-5) in place of the run's own, into ``step_<STEP>_skill<K>.json`` (and ``.mp4``).

``policy=NAME`` plays a parameters-only policy file (:mod:`dacan_jax.policy`; a path, or one of the
committed ``experiments/policies/NAME.npz``) with no run and no training, and writes the same JSON and
video to ``out`` (default ``runs/policies/NAME/``) as ``evaluation.json`` and ``greedy_episode.mp4``.

Arguments are ``key=value`` like the trainer's: ``run`` or ``policy`` (one of them), ``episodes`` (10),
``checkpoint`` (newest), ``video`` (false), ``video_format`` (mp4|gif), ``seed`` (10000), ``out``, ``doom_skill``
(the run's own).
"""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from dacan_jax.errors import UsageError

DEFAULTS = {"run": None, "policy": None, "episodes": "10", "checkpoint": None, "video": "false", "video_format": "mp4",
            "seed": "10000", "out": None, "doom_skill": None}


class LoadedRun(NamedTuple):
    config: Any  # the run's composed config (an OmegaConf DictConfig over dacan_jax.config.Config)
    agent: Any
    state: Any
    step: int
    meta: dict


def parse_args(argv: list[str]) -> dict:
    args = dict(DEFAULTS)
    for arg in argv:
        key, sep, value = arg.partition("=")
        if not sep or key not in DEFAULTS:
            raise UsageError(f"unknown argument {arg!r}; valid: {', '.join(k + '=...' for k in DEFAULTS)}")
        args[key] = value
    if bool(args["run"]) == bool(args["policy"]):
        raise UsageError("give one of run=RUN_DIR (a directory written by python -m dacan_jax.train) or policy=NAME "
                         "(a file written by python -m dacan_jax.policy)")
    if args["policy"] and args["checkpoint"] is not None:
        raise UsageError("checkpoint= goes with run=, not with policy= (a policy file holds one checkpoint)")
    if args["run"] and args["out"] is not None:
        raise UsageError("out= goes with policy=; a run's evaluation is written into RUN_DIR/evaluation/")
    numeric = ("checkpoint",) if args["checkpoint"] not in (None, "best") else ()
    for key in ("episodes", "seed") + tuple(k for k in numeric + ("doom_skill",) if args[k] is not None):
        try:
            args[key] = int(args[key])
        except ValueError:
            raise UsageError(f"{key}={args[key]!r}; it must be an integer") from None
    if args["doom_skill"] is not None:
        from dacan_jax.envs.vizdoom_env import check_skill

        check_skill("doom_skill", args["doom_skill"])
    if args["episodes"] < 1:
        raise UsageError(f"episodes={args['episodes']}; it must be a positive integer")
    if args["video"].lower() not in ("true", "false"):
        raise UsageError(f"video={args['video']!r}; valid: true, false")
    args["video"] = args["video"].lower() == "true"
    if args["video_format"] not in ("mp4", "gif"):
        raise UsageError(f"video_format={args['video_format']!r}; valid: mp4, gif")
    return args


def load_config(run_dir: Path):
    """The run's composed config, checked against the structured schema."""
    from omegaconf import OmegaConf

    from dacan_jax.config import Config

    path = run_dir / ".hydra" / "config.yaml"
    if not path.exists():
        raise UsageError(f"run={str(run_dir)!r} has no {path.relative_to(run_dir)}; is it a dacan_jax.train run directory?")
    return OmegaConf.merge(OmegaConf.structured(Config), OmegaConf.load(path))


def load_run(run_dir: str | Path, step: int | str | None = None) -> LoadedRun:
    """Build the run's agent and restore its state from checkpoint ``step`` (default: the newest; ``"best"``: the
    one in ``RUN_DIR/best/``, the highest of the evaluations in training).

    The replay buffer is not loaded. Usable from a notebook: ``load_run("runs/...").state``.
    """
    from dacan_jax.checkpointing import Checkpointer, checkpoint_steps

    run_dir = Path(run_dir).resolve()
    if step == "best":
        return load_best(run_dir)
    steps = checkpoint_steps(run_dir)
    if not steps:
        raise UsageError(f"run={str(run_dir)!r} has no checkpoint (expected {run_dir / 'checkpoints'}/<step>/)")
    if step is not None and step not in steps:
        raise UsageError(f"checkpoint={step} is not in {run_dir / 'checkpoints'}; valid: {', '.join(map(str, steps))}")
    cfg, agent, template = run_agent(run_dir)
    checkpointer = Checkpointer(run_dir / "checkpoints", keep=max(len(steps), 1), save_buffer=False)
    if step is None:  # the newest that restores
        from dacan_jax.checkpointing import restore_newest

        state, meta, _ = restore_newest(checkpointer, template, None, run_dir)
        return LoadedRun(cfg, agent, state, int(meta["env_step"]), meta)
    return restore_one(cfg, agent, template, checkpointer, run_dir / "checkpoints", step)


def load_best(run_dir: Path) -> LoadedRun:
    """The run's agent with the state of ``RUN_DIR/best/<step>/`` (:func:`load_run` with ``step="best"``)."""
    from dacan_jax.checkpointing import Checkpointer

    directory = run_dir / "best"
    steps = sorted(int(p.name) for p in directory.iterdir() if p.name.isdigit()) if directory.is_dir() else []
    if not steps:
        raise UsageError(f"checkpoint=best: {directory} holds no checkpoint (a run saves one with train.eval_every_steps > 0)")
    cfg, agent, template = run_agent(run_dir)
    return restore_one(cfg, agent, template, Checkpointer(directory, keep=1, save_buffer=False), directory, steps[-1])


def run_agent(run_dir: Path):
    """The run's config, its agent, and a state to restore into (the agent's init, compiled as one program: faster
    than op by op, as train.py does)."""
    import jax

    from dacan_jax import config as config_lib
    from dacan_jax.agents import make
    from dacan_jax.envs.factory import environment

    cfg = load_config(run_dir)
    agent = make(cfg.agent.name, environment(cfg.env, cfg.seed).spec, config_lib.to_agent_config(cfg.agent))
    return cfg, agent, jax.jit(agent.init)(jax.random.key(0))


def restore_one(cfg, agent, template, checkpointer, directory: Path, step: int) -> LoadedRun:
    """Checkpoint ``step`` of ``directory`` (no buffer); one that does not restore is a one-line UsageError."""
    try:
        state, meta = checkpointer.restore(template, buffer=None, step=step)
    except Exception as error:
        raise UsageError(f"cannot restore the checkpoint in {directory / str(step)}: {type(error).__name__}: "
                         f"{str(error).splitlines()[0] if str(error) else ''}") from None
    return LoadedRun(cfg, agent, state, int(meta["env_step"]), meta)


def summarise(results: list[dict]) -> dict:
    summary = {"episodes": len(results)}
    for key in ("return", "kills", "length"):
        values = np.asarray([r[key] for r in results if key in r], dtype=np.float64)
        if values.size:
            summary[key] = {"mean": float(values.mean()), "std": float(values.std()),
                            "min": float(values.min()), "max": float(values.max())}
    return summary


def write_video(frames: list[np.ndarray], path: Path, fps: float) -> None:
    """mp4 as H.264 in yuv420p, which browsers and GitHub play (through the ffmpeg that the
    imageio-ffmpeg wheel ships); gif through Pillow (a matplotlib dependency)."""
    if path.suffix == ".gif":
        from PIL import Image

        images = [Image.fromarray(f) for f in frames]
        images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
        return
    import warnings

    import imageio_ffmpeg

    # subprocess's fork-then-exec of ffmpeg is safe beside JAX's threads; JAX's warning about fork is not for it.
    warnings.filterwarnings("ignore", message="os.fork\\(\\) was called", category=RuntimeWarning)
    height, width = frames[0].shape[:2]
    # yuv420p halves the chroma resolution, so H.264 wants even sides: pad the odd one by a row/column.
    pad = ((0, height % 2), (0, width % 2), (0, 0))
    writer = imageio_ffmpeg.write_frames(str(path), (width + width % 2, height + height % 2), fps=fps, codec="libx264",
                                         pix_fmt_in="rgb24", pix_fmt_out="yuv420p", macro_block_size=1,
                                         output_params=["-movflags", "+faststart"])
    writer.send(None)  # start the encoder
    try:
        for frame in frames:
            writer.send(np.ascontiguousarray(np.pad(frame, pad, mode="edge")))
    finally:
        writer.close()


def evaluate(args: dict, signals=None) -> int:
    from dacan_jax.envs.factory import environment
    from dacan_jax.loop import greedy_episodes

    if args["policy"]:
        from dacan_jax import policy as policy_lib

        played = policy_lib.load(args["policy"])
        source = policy_lib.resolve(args["policy"])
        run = LoadedRun(played.config, played.agent, played.state, int(played.meta["step"]), played.meta)
        out_dir = Path(args["out"] or Path("runs") / "policies" / source.stem).resolve()
        json_path, video_path = out_dir / "evaluation.json", out_dir / f"greedy_episode.{args['video_format']}"
        where, name = source, source.name
    else:
        run_dir = Path(args["run"]).resolve()
        run = load_run(run_dir, args["checkpoint"])
        out_dir = run_dir / "evaluation"
        stem = f"{'best_' if args['checkpoint'] == 'best' else ''}step_{run.step}"
        json_path, video_path = out_dir / f"{stem}.json", out_dir / f"{stem}.{args['video_format']}"
        where, name = run_dir, run_dir.name
    described, skill = environment(run.config.env, args["seed"]), args["doom_skill"]
    if skill is not None:
        if not described.vizdoom:
            raise UsageError(f"doom_skill={skill}: {where} plays {run.config.env.id!r}, not a ViZDoom scenario")
        env_conf = run.config.env.copy()
        env_conf.doom_skill = skill
        described = environment(env_conf, args["seed"])  # no engine starts here
        json_path = json_path.with_name(f"{json_path.stem}_skill{skill}.json")
        video_path = video_path.with_name(f"{video_path.stem}_skill{skill}{video_path.suffix}")
    which = "the best checkpoint, " if args["checkpoint"] == "best" else ""
    print(f"evaluating {run.config.agent.name} on {described.name} from {where} at {which}step {run.step}, "
          f"{args['episodes']} greedy episodes" + (f" at Doom's skill {skill}" if skill is not None else ""), flush=True)
    # ViZDoom renders its own screen; a gymnasium environment renders only when a video is asked for.
    render_mode = "rgb_array" if described.vizdoom or args["video"] else None
    try:
        env = described.make(args["seed"], render_mode=render_mode)
    except Exception as error:
        if render_mode is None:
            raise
        raise UsageError(f"video=true: {described.name} cannot render rgb_array frames ({type(error).__name__}: "
                         f"{(str(error).splitlines() or [''])[0]})") from None
    try:
        results, frames = greedy_episodes(env, run.agent, run.state, args["episodes"], seed=args["seed"],
                                          record_first=args["video"],
                                          check_stop=signals.check if signals is not None else None)
    finally:
        env.close()
    # Paths relative to the run directory, so that the file means the same on any machine.
    best = {"checkpoint": "best", "validation_return": run.meta.get("eval_return")} if args["checkpoint"] == "best" else {}
    summary = {("policy" if args["policy"] else "run"): name, "checkpoint_step": run.step, **best, "seed": args["seed"],
               **({"doom_skill": skill} if skill is not None else {}), **summarise(results), "per_episode": results}
    out_dir.mkdir(parents=True, exist_ok=True)
    if args["video"]:
        video = video_path
        write_video(frames, video, described.fps)  # one frame per agent step (ViZDoom: 35 tics a second / frame skip)
        summary["video"] = str(video.relative_to(out_dir.parent if not args["policy"] else out_dir))
        summary["video_frames"] = len(frames)
    json_path.write_text(json.dumps(summary, indent=2))
    print(f"{'':8}{'mean':>9}{'std':>9}{'min':>9}{'max':>9}")
    for key in ("return", "kills", "length"):
        if key in summary:
            s = summary[key]
            print(f"{key:8}{s['mean']:9.2f}{s['std']:9.2f}{s['min']:9.2f}{s['max']:9.2f}")
    print(f"wrote {json_path}" + (f" and {video} ({len(frames)} frames)" if args["video"] else ""))
    return 0


def main(argv: list[str] | None = None) -> int:
    from dacan_jax import faults

    logging.getLogger("absl").setLevel(logging.WARNING)
    signals = faults.StopSignals()  # evaluation writes nothing until the end: a signal stops at once
    faults.EngineWatchdog.start()
    try:
        return evaluate(parse_args(sys.argv[1:] if argv is None else argv), signals)
    except (UsageError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except faults.Stopped as stop:
        print(f"stopped by {stop.signal_name} during the evaluation; nothing written", flush=True)
        return faults.exit_code(stop.signal_name)
    finally:
        faults.EngineWatchdog.stop()
        signals.restore()


if __name__ == "__main__":
    raise SystemExit(main())
