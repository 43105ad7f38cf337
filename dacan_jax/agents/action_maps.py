"""How the baselines' own actions become the hybrid environment's ``(a_d, a_c)`` (paper section 6).

- :class:`TurnTable` (DDQN): one flat discrete index per (discrete action, turn offset) pair, the
  turns discretised to the experiment's offsets (``EnvSpec.discretised_turns``).
- :class:`ButtonMapping` (DDPG, MADDPG): one continuous output per button, pressed when > 0; the
  pressed set names a discrete action ("if both Shoot and Walk are selected we map that to the
  discrete action WalkAndShoot, and in the case of no actions being taken, it will be the
  equivalent of a NoOp").
"""

from __future__ import annotations

import numpy as np

from dacan_jax.types import DISCRETE_ACTION_BUTTONS, EnvSpec, make_turn_actions


class TurnTable:
    """Flat index -> (a_d, a_c); ``len(table)`` discrete actions for DDQN."""

    def __init__(self, spec: EnvSpec):
        if spec.num_continuous == 0:  # a discrete-only environment: the table is the identity
            pairs = [(d, 0.0) for d in range(spec.num_discrete)]
            self.names = list(spec.discrete_action_names or map(str, range(spec.num_discrete)))
        else:
            if spec.discretised_turns is None:
                raise ValueError("a discrete-only agent on an environment with continuous actions needs its turns "
                                 "discretised: set env.discretised_turns or env.discretised_turn_step")
            names = spec.discrete_action_names or tuple(map(str, range(spec.num_discrete)))
            pairs = make_turn_actions(names, spec.discretised_turns, spec.turn_combine)
            self.names = [names[d] + (f"{t:+g}deg" if t else "") for d, t in pairs]
        self.discrete = np.asarray([d for d, _ in pairs], dtype=np.int64)
        self.continuous = np.zeros((len(pairs), spec.num_continuous), dtype=np.float32)
        if spec.num_continuous:
            self.continuous[:, 0] = [t / spec.max_turn_degrees for _, t in pairs]  # turn; look stays 0

    def __len__(self) -> int:
        return len(self.discrete)

    def to_env_action(self, index: int, continuous: np.ndarray) -> tuple[int, np.ndarray]:
        return int(self.discrete[index]), self.continuous[index]


class ButtonMapping:
    """Threshold mapping from one value per button to the discrete action with those buttons."""

    def __init__(self, discrete_action_names: tuple[str, ...] | None, num_discrete: int):
        if discrete_action_names is None:
            if num_discrete != 1:
                raise ValueError(f"the threshold mapping needs the names of the {num_discrete} discrete actions "
                                 f"(their ViZDoom buttons); this environment gives none")
            discrete_action_names = ("NoOp",)
        # Buttons that every discrete action presses together or not at all (Run's MOVE_FORWARD and SPEED, where no
        # action walks) are one output, named "MOVE_FORWARD+SPEED"; in the paper's sets each button is its own.
        presses = {name: frozenset(DISCRETE_ACTION_BUTTONS[name]) for name in discrete_action_names}
        groups: dict[tuple[str, ...], list[str]] = {}
        for button in dict.fromkeys(b for name in discrete_action_names for b in DISCRETE_ACTION_BUTTONS[name]):
            groups.setdefault(tuple(name for name in discrete_action_names if button in presses[name]), []).append(button)
        members = list(groups.values())
        self.buttons = tuple("+".join(group) for group in members)
        combos = {presses[name]: i for i, name in enumerate(discrete_action_names)}
        self.index = np.zeros(2 ** len(self.buttons), dtype=np.int64)  # bit mask of pressed outputs -> a_d
        for mask in range(len(self.index)):
            pressed = frozenset(b for j, group in enumerate(members) if mask >> j & 1 for b in group)
            if pressed not in combos:
                raise ValueError(f"the discrete actions {list(discrete_action_names)} cannot express the buttons "
                                 f"{sorted(pressed) or 'none'} pressed together; the threshold mapping needs every "
                                 f"combination of {list(self.buttons)} (NoOp for none)")
            self.index[mask] = combos[pressed]

    def __len__(self) -> int:
        return len(self.buttons)

    def discrete_action(self, button_values: np.ndarray) -> int:
        """f(x) = pressed if x > 0 else not, per button; the pressed set's discrete action index."""
        pressed = np.asarray(button_values) > 0
        return int(self.index[int(np.dot(pressed, 1 << np.arange(len(self.buttons))))])

    def to_env_action(self, discrete: int, continuous: np.ndarray) -> tuple[int, np.ndarray]:
        """``continuous`` = [one value per button, then the environment's continuous actions]."""
        b = len(self.buttons)
        return self.discrete_action(continuous[:b]), np.asarray(continuous[b:], dtype=np.float32)
