# NNC: an independent DDQN (discrete actions) and DDPG (continuous actions).
# Every value is the library's (NncConfig() in dacan_jax/agents/nnc.py, with the
# paper's value beside each that differs); override any on the command line (agent.tau=0.01).
defaults:
  - nnc_schema
  - _self_
