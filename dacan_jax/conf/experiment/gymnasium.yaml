# @package _global_
# Any registered gymnasium id with a hybrid action space (Tuple(Discrete(k), Box(n)), or a Box per discrete
# action): python -m dacan_jax.train experiment=gymnasium env.id=SomeEnv-v0 agent=dacan [env.kwargs.x=1].
# Observations are state vectors (dacan_jax/envs/gymnasium_env.py); the torso is an MLP. The agents'
# widths for state vectors are in experiment_agent/gymnasium_<agent>.yaml.
env:
  id: ""  # give one: a registered id, or module:Id to import the module that registers it
train:
  learning_starts: 1000
  train_freq: 1
  batch_size: 64
