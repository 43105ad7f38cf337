# P-DQN (Xiong et al. 2018), with the MP-DQN authors' Platform settings (PdqnConfig.paper(): the same values as the default).
defaults:
  - pdqn_paper_schema
  - _self_
