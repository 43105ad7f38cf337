"""Reading checkpoints written by earlier layouts of the training state.

The parameters' layout changed three times, always for speed (docs/performance.md), with the same
numbers after each change, and DDQN's state once, for the shared agent contract:

1. The critic's "actor to critic" layer (DACAN, DDPG, MADDPG, NNC) was one dense layer over [features,
   actions], ``{"kernel": (F + n, W), "bias": (W,)}``; it became its two row blocks,
   ``{"kernel_features": (F, W), "kernel_actions": (n, W), "bias": (W,)}``.
2. Hybrid SAC's twin heads were ``nn.vmap``-ed dense layers, ``heads/Dense_0`` (2, F + n, W) and
   ``heads/Dense_1`` (2, W, k); the two actor-to-critic layers became one layer of two blocks,
   (F, 2W) and (n, 2W), and the Q layers ``q_kernel`` (2, W, k) and ``q_bias`` (2, k).
3. Every weight of a dense layer is now stored (outputs, inputs), PyTorch's layout: flax's ``nn.Dense``
   ``{"kernel": (inputs, features), "bias"}`` became ``networks.Dense`` ``{"weight": (features, inputs),
   "bias"}`` (stacked layers, the continuous actors', transpose their last two axes), and the
   actor-to-critic layer's blocks became ``{"weight_features": (W, F), "weight_actions": (W, n)}``.
4. DDQN's ``opt_state`` field became ``opt_states``, the name every other agent's state has.

``to_template(raw, template)`` rewrites a checkpoint's raw tree (orbax's nested dicts and lists, no
template) wherever it holds an old layout, then arranges its leaves in ``template``'s structure. The
optimizers' moments mirror the parameters, so they are rewritten by the same rules.
"""

from __future__ import annotations

from typing import Any

import jax
import numpy as np


def _plain(path) -> tuple:
    """A tree path as plain keys: attribute and dict names, sequence indices."""
    keys = []
    for entry in path:
        for attribute in ("name", "key", "idx"):
            if hasattr(entry, attribute):
                keys.append(getattr(entry, attribute))
                break
    return tuple(keys)


def _rewrite(node: Any, template: Any) -> Any:
    """``node`` with every old layout replaced by the new one that ``template`` (the same place in the
    new structure, or None) holds."""
    if isinstance(node, dict):
        node = dict(node)
        sub = template if isinstance(template, dict) else {}
        if "opt_state" in node and "opt_states" in sub and "opt_states" not in node:  # DDQN's state before change 4
            node["opt_states"] = node.pop("opt_state")
        layer, new_layer = node.get("actor_to_critic_layer"), sub.get("actor_to_critic_layer")

        def split(kernel, bias):  # the layer as one (F + n, W) kernel -> today's (W, F) and (W, n) weights
            features = np.shape(new_layer["weight_features"])[1]
            return {"weight_features": kernel[:features].T, "weight_actions": kernel[features:].T, "bias": bias}

        if isinstance(layer, dict) and new_layer is not None and "weight_features" in new_layer:
            if "kernel" in layer:  # before change 1
                node["actor_to_critic_layer"] = split(np.asarray(layer["kernel"]), layer["bias"])
            elif "kernel_features" in layer:  # after change 1, before change 3
                kernel = np.concatenate([np.asarray(layer["kernel_features"]), np.asarray(layer["kernel_actions"])])
                node["actor_to_critic_layer"] = split(kernel, layer["bias"])
        for name, child in node.items():  # flax's dense layers -> networks.Dense
            new_child = sub.get(name)
            if (isinstance(child, dict) and "kernel" in child and isinstance(new_child, dict)
                    and "weight" in new_child and "kernel" not in new_child):
                rest = {k: v for k, v in child.items() if k != "kernel"}
                node[name] = {"weight": np.swapaxes(np.asarray(child["kernel"]), -1, -2), **rest}
        heads = node.get("heads")
        if isinstance(heads, dict) and "Dense_0" in heads and new_layer is not None and "q_kernel" in sub:  # before change 2
            kernel = np.asarray(heads["Dense_0"]["kernel"])  # (2, F + n, W): head j's layer at [j]
            side_by_side = np.concatenate(list(kernel), axis=1)  # (F + n, 2W): head j's columns in block j
            node.pop("heads")
            node["actor_to_critic_layer"] = split(side_by_side, np.asarray(heads["Dense_0"]["bias"]).reshape(-1))
            node["q_kernel"], node["q_bias"] = heads["Dense_1"]["kernel"], heads["Dense_1"]["bias"]
        return {k: _rewrite(v, sub.get(k)) for k, v in node.items()}
    if isinstance(node, (list, tuple)):
        children = list(template) if isinstance(template, (list, tuple)) else []
        return type(node)(_rewrite(v, children[i] if i < len(children) else None) for i, v in enumerate(node))
    return node


def _as_raw(template: Any) -> Any:
    """``template`` as orbax writes it: NamedTuples as dicts of their fields, other tuples as lists."""
    if hasattr(template, "_fields"):
        return {f: _as_raw(getattr(template, f)) for f in template._fields}
    if isinstance(template, dict):
        return {k: _as_raw(v) for k, v in template.items()}
    if isinstance(template, (list, tuple)):
        return [_as_raw(v) for v in template]
    return template


def to_template(raw: Any, template: Any) -> Any:
    """The checkpoint ``raw`` (restored without a template) in ``template``'s structure, old layouts
    rewritten. Raises ``ValueError`` naming the first leaf of ``template`` it cannot fill, or the
    first whose shape differs."""
    rewritten = _rewrite(raw, _as_raw(template))
    found = {_plain(path): leaf for path, leaf in jax.tree_util.tree_flatten_with_path(rewritten)[0]}
    paths_and_leaves, treedef = jax.tree_util.tree_flatten_with_path(template)
    leaves = []
    for path, leaf in paths_and_leaves:
        key = _plain(path)
        if key not in found:
            raise ValueError(f"the checkpoint has no {'/'.join(map(str, key))}")
        value = found[key]
        if np.shape(value) != np.shape(leaf):
            raise ValueError(f"{'/'.join(map(str, key))} has shape {np.shape(value)} in the checkpoint, "
                             f"{np.shape(leaf)} in this agent")
        leaves.append(jax.numpy.asarray(value, dtype=getattr(leaf, "dtype", None)))
    return jax.tree.unflatten(treedef, leaves)
