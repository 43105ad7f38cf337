# MP-DQN (Bester, James and Konidaris 2019): P-DQN with one pass of the Q network per discrete action.
# Every value is the library's (MpdqnConfig() in dacan_jax/agents/pdqn.py, the MP-DQN authors' Platform
# settings); override any on the command line (agent.tau=0.05).
defaults:
  - mpdqn_schema
  - _self_
