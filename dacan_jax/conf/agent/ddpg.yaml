# DDPG: one tanh output per button (pressed when > 0) and per continuous action.
# Every value is the library's (DdpgConfig() in dacan_jax/agents/ddpg.py, with the
# paper's value beside each that differs); override any on the command line (agent.tau=0.01).
defaults:
  - ddpg_schema
  - _self_
