"""The contracts between the parts: what an agent knows of an environment (:class:`EnvSpec`), the
action it emits (:class:`Action`), the minibatch it learns from (:class:`Batch`), and the action
vocabulary that environments and agents share (button sets, the discretised-turn table).

This module sits below ``envs``, ``replay`` and ``agents`` and imports none of them, so that
importing the agents starts no engine and loads neither ViZDoom nor OpenCV.
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import jax
import numpy as np


class EnvSpec(NamedTuple):
    obs_shape: tuple[int, ...]  # (height, width, frame_stack) uint8 frames, or (d,) float32 state vectors
    num_discrete: int  # k discrete actions
    num_continuous: int  # n continuous actions in [-1, 1]
    # What the baselines need to map their own actions onto the environment's: the names of the
    # discrete actions (ViZDoom button sets, for DDPG's threshold mapping) and the degrees that a
    # continuous action of 1 turns (for DDQN's discretised turns). None where there are none.
    discrete_action_names: tuple[str, ...] | None = None
    max_turn_degrees: float | None = None
    # How discrete-only agents (DDQN) turn: these offsets in degrees, combined with the discrete
    # actions by "union" or "product" (see :func:`make_turn_actions`). None: not discretised.
    discretised_turns: tuple[float, ...] | None = None
    turn_combine: str = "union"
    # Which of the n continuous entries parameterise which discrete action (Platform: ((0,), (1,), (2,))),
    # for MP-DQN's passes; None where every discrete action reads all n (ViZDoom's turn).
    parameter_blocks: tuple[tuple[int, ...], ...] | None = None


class Action(NamedTuple):
    discrete: jax.Array  # () int32, the index a_d
    continuous: jax.Array  # (n,) float32 in [-1, 1]


class Batch(NamedTuple):
    obs: np.ndarray  # (B, H, W, S) uint8, or (B, d) float32 state vectors
    action_discrete: np.ndarray  # (B,) int32
    action_continuous: np.ndarray  # (B, n) float32
    reward: np.ndarray  # (B,) float32
    terminated: np.ndarray  # (B,) float32: 1 where s_{t+1} is terminal (no bootstrap)
    next_obs: np.ndarray  # as obs
    # (B,) float32 gamma^k for an n-step batch (k steps to ``next_obs``); None for one-step batches,
    # whose targets use the agent's gamma (see ``agents.base.bootstrap_discount``).
    discount: np.ndarray | None = None
    # (B,) float32 importance-sampling weights of a prioritized batch (``replay.PrioritizedReplayBuffer``), which
    # weigh each transition's squared TD error in the critic's loss; None for uniform replay.
    weight: np.ndarray | None = None


# Discrete actions are named sets of buttons; a step presses exactly one set (paper section 6). Run and RunAndShoot
# hold Doom's SPEED (run) button with MOVE_FORWARD: twice the walking speed (tests/test_env.py); the paper's sets walk.
DISCRETE_ACTION_BUTTONS: dict[str, tuple[str, ...]] = {
    "NoOp": (),
    "Shoot": ("ATTACK",),
    "Walk": ("MOVE_FORWARD",),
    "WalkAndShoot": ("MOVE_FORWARD", "ATTACK"),
    "Run": ("MOVE_FORWARD", "SPEED"),
    "RunAndShoot": ("MOVE_FORWARD", "SPEED", "ATTACK"),
    "WalkBackward": ("MOVE_BACKWARD",),
    "StrafeLeft": ("MOVE_LEFT",),
    "StrafeRight": ("MOVE_RIGHT",),
    # Sidesteps at running speed while firing: with the walk and the turn as continuous actions, the discrete actor
    # picks the side (or neither) at each step, where one continuous strafe output commits to one side.
    "RunLeftAndShoot": ("MOVE_LEFT", "SPEED", "ATTACK"),
    "RunRightAndShoot": ("MOVE_RIGHT", "SPEED", "ATTACK"),
    "Use": ("USE",),
}


def make_turn_actions(
    discrete_action_names: Sequence[str], turn_degrees: Sequence[float], combine: str
) -> list[tuple[int, float]]:
    """The discrete-only action table: a list of ``(discrete_index, turn_degrees)``.

    ``combine="union"``: every discrete action without turning, then each turn with ``NoOp``
    (k + len(turns) actions). ``combine="product"``: every discrete action with every turn and
    with no turn (k * (len(turns) + 1) actions, minus duplicates).
    """
    if combine == "union":
        if "NoOp" not in discrete_action_names:
            raise ValueError(f"combine='union' needs a 'NoOp' discrete action to turn with; got {list(discrete_action_names)}")
        noop = list(discrete_action_names).index("NoOp")
        table = [(d, 0.0) for d in range(len(discrete_action_names))]
        table += [(noop, float(t)) for t in turn_degrees if t != 0]
    elif combine == "product":
        turns = [0.0] + [float(t) for t in turn_degrees if t != 0]
        table = [(d, t) for d in range(len(discrete_action_names)) for t in turns]
    else:
        raise ValueError(f"combine={combine!r}; valid: 'union', 'product'")
    return table

