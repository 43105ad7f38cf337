# Double DQN over the experiment's discrete actions and discretised turns (env.discretised_turns).
# Every value is the library's (DdqnConfig() in dacan_jax/agents/ddqn.py, with the
# paper's value beside each that differs); override any on the command line (agent.tau=0.01).
defaults:
  - ddqn_schema
  - _self_
