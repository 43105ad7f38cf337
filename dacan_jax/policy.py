"""Trained policies as small files that anyone can play: the online parameters of a run's checkpoint that
the greedy ``act`` reads, and nothing else (no critic heads that acting does not use, no optimizer state,
no targets, no replay buffer), in a NumPy ``.npz`` archive that loads with ``allow_pickle=False``, so that
opening one runs no code.

``python -m dacan_jax.policy run=RUN_DIR out=experiments/policies/NAME.npz [checkpoint=STEP]`` writes one;
``python -m dacan_jax.evaluate policy=NAME`` plays it (``NAME`` is a file, or one of the committed
``experiments/policies/NAME.npz``). The archive holds one array per parameter, in the order of the
agent's parameter tree (those that acting reads), and ``__meta__``: a JSON text with the format, the agent's name, the run's
composed config (agent, environment, experiment), the checkpoint's step and episodes, and the code
that made the run (its ``provenance.json``).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from dacan_jax.errors import UsageError

FORMAT = "dacan_jax.policy/1"
POLICY_DIR = Path(__file__).resolve().parent.parent / "experiments" / "policies"  # in a checkout of the repository


class Policy(NamedTuple):
    config: Any  # the run's composed config (OmegaConf, over dacan_jax.config.Config)
    agent: Any
    state: Any  # a full training state whose online parameters and step are the policy's (act reads no more)
    meta: dict


def parameter_names(tree) -> list[str]:
    import jax

    return [jax.tree_util.keystr(path) for path, _ in jax.tree_util.tree_flatten_with_path(tree)[0]]


def read_by_act(agent, state, obs_shape: tuple[int, ...]) -> list[bool]:
    """Which leaves of ``state.params.online`` the greedy ``act`` reads (DACAN's acting reads the torso and
    the actors, not the critic's heads): a liveness pass, from the outputs back, over the jaxpr of ``act``
    with the parameters as its inputs. An input of a nested call counts as read, so it errs toward keeping."""
    import jax

    leaves, treedef = jax.tree.flatten(state.params.online)
    from dacan_jax.networks import dummy_obs

    obs, key = dummy_obs(obs_shape)[0], jax.random.key(0)
    noise = agent.init_noise(key)

    def act(*online):
        params = state.params._replace(online=jax.tree.unflatten(treedef, online))
        action, _ = agent.pure_act(state._replace(params=params), obs, noise, key, False)
        return action

    jaxpr = jax.make_jaxpr(act)(*leaves).jaxpr
    live = {v for v in jaxpr.outvars if not hasattr(v, "val")}  # a Literal has a .val, a Var has not
    for eqn in reversed(jaxpr.eqns):
        if any(v in live for v in eqn.outvars):
            live.update(v for v in eqn.invars if not hasattr(v, "val"))
    return [v in live for v in jaxpr.invars]


def export(run_dir: str | Path, out: str | Path, step: int | None = None) -> Path:
    """Write the online parameters of ``run_dir``'s checkpoint ``step`` (the newest by default) to ``out``."""
    import jax
    from omegaconf import OmegaConf

    from dacan_jax.envs.factory import env_name, environment
    from dacan_jax.evaluate import load_run

    run_dir = Path(run_dir).resolve()
    run = load_run(run_dir, step)
    leaves = jax.tree.leaves(run.state.params.online)
    obs_shape = environment(run.config.env, run.config.seed).spec.obs_shape
    kept = read_by_act(run.agent, run.state, obs_shape)
    provenance = run_dir / "provenance.json"
    meta = {"format": FORMAT, "agent": run.config.agent.name, "experiment": env_name(run.config.env),
            "config": OmegaConf.to_container(run.config, resolve=True), "step": run.step,
            "episodes": int(run.meta.get("episodes", 0)), "run": run_dir.name,
            "provenance": json.loads(provenance.read_text()) if provenance.exists() else None,
            "parameters": parameter_names(run.state.params.online), "stored": kept}
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    arrays = {f"p{i:03d}": np.asarray(leaf) for i, (leaf, keep) in enumerate(zip(leaves, kept)) if keep}
    with open(out, "wb") as f:  # np.savez would add ".npz" to a name without it
        np.savez_compressed(f, __meta__=np.array(json.dumps(meta)), **arrays)
    return out


def resolve(name: str) -> Path:
    """A policy file: ``name`` itself where it exists, else ``experiments/policies/<name>.npz``."""
    path = Path(name)
    if path.is_file():
        return path
    committed = POLICY_DIR / f"{name}.npz"
    if committed.is_file():
        return committed
    known = sorted(p.stem for p in POLICY_DIR.glob("*.npz")) if POLICY_DIR.is_dir() else []
    raise UsageError(f"policy={name!r} is neither a file nor one of experiments/policies/*.npz"
                     + (f" ({', '.join(known)})" if known else ""))


def load(name: str | Path) -> Policy:
    """The agent of a policy file and a state that acts as the trained one did; a file that does not fit the
    agent its config builds (another format, other parameter names or shapes) is a :class:`UsageError`."""
    import jax
    from omegaconf import OmegaConf

    from dacan_jax import config as config_lib
    from dacan_jax.agents import make
    from dacan_jax.envs.factory import environment

    path = resolve(str(name))
    try:
        with np.load(path, allow_pickle=False) as archive:
            meta = json.loads(str(archive["__meta__"]))
            arrays = {k: archive[k] for k in archive.files if k != "__meta__"}
    except (OSError, ValueError, KeyError) as error:
        raise UsageError(f"policy file {path} cannot be read: {type(error).__name__}: "
                         f"{(str(error).splitlines() or [''])[0]}") from None
    if meta.get("format") != FORMAT:
        raise UsageError(f"policy file {path} has format {meta.get('format')!r}; this version reads {FORMAT!r}")
    cfg = OmegaConf.merge(OmegaConf.structured(config_lib.Config), OmegaConf.create(meta["config"]))
    agent = make(cfg.agent.name, environment(cfg.env, cfg.seed).spec,
                 config_lib.to_agent_config(cfg.agent))
    state = jax.jit(agent.init)(jax.random.key(0))
    leaves, treedef = jax.tree.flatten(state.params.online)
    names = parameter_names(state.params.online)
    stored = meta.get("stored", [])
    if meta.get("parameters") != names or len(stored) != len(leaves) or sum(stored) != len(arrays):
        raise UsageError(f"policy file {path}: its {len(meta.get('parameters', []))} parameters do not fit the "
                         f"{len(leaves)} of {cfg.agent.name} as its config builds them")
    loaded = []
    for i, (leaf, name_, keep) in enumerate(zip(leaves, names, stored)):
        if not keep:  # a parameter that acting does not read: the template's stands in for it
            loaded.append(np.asarray(leaf))
            continue
        value = arrays[f"p{i:03d}"]
        if value.shape != leaf.shape or value.dtype != leaf.dtype:
            raise UsageError(f"policy file {path}: parameter {name_} has shape {value.shape} {value.dtype}; "
                             f"{cfg.agent.name} as configured needs {tuple(leaf.shape)} {leaf.dtype}")
        loaded.append(value)
    online = jax.tree.unflatten(treedef, [jax.numpy.asarray(v) for v in loaded])
    state = state._replace(params=state.params._replace(online=online, target=online),
                           step=jax.numpy.asarray(meta["step"], dtype=state.step.dtype))
    return Policy(cfg, agent, state, meta)


def main(argv: list[str] | None = None) -> int:
    args = {"run": None, "out": None, "checkpoint": None}
    try:
        for arg in sys.argv[1:] if argv is None else argv:
            key, sep, value = arg.partition("=")
            if not sep or key not in args:
                raise UsageError(f"unknown argument {arg!r}; valid: run=RUN_DIR out=FILE.npz [checkpoint=STEP]")
            args[key] = value
        if not args["run"] or not args["out"]:
            raise UsageError("run=RUN_DIR and out=FILE.npz are required")
        try:
            step = None if args["checkpoint"] is None else int(args["checkpoint"])
        except ValueError:
            raise UsageError(f"checkpoint={args['checkpoint']!r}; it must be an integer") from None
        out = export(args["run"], args["out"], step)
    except UsageError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(f"wrote {out} ({out.stat().st_size / 2**20:.1f} MiB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
