# P-DQN (Xiong et al. 2018).
# Every value is the library's (PdqnConfig() in dacan_jax/agents/pdqn.py, the MP-DQN authors' Platform
# settings); override any on the command line (agent.tau=0.05).
defaults:
  - pdqn_schema
  - _self_
