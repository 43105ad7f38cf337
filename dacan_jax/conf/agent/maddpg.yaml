# MADDPG: one tanh output per button (pressed when > 0) and per continuous action.
# Every value is the library's (MaddpgConfig() in dacan_jax/agents/maddpg.py, with the
# paper's value beside each that differs); override any on the command line (agent.tau=0.01).
defaults:
  - maddpg_schema
  - _self_
