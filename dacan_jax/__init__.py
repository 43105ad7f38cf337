"""dacan_jax: DACAN and hybrid-action baselines in JAX/Flax, on ViZDoom.

Importing the package registers the gymnasium ids ``dacan_jax/DefendTheCenter-v0`` and
``dacan_jax/DeadlyCorridor-v0`` (:mod:`dacan_jax.registration`); it starts no engine.
"""

from dacan_jax.registration import register as _register_gymnasium_ids

_register_gymnasium_ids()
