# MP-DQN (Bester, James and Konidaris 2019): P-DQN with one pass of the Q network per discrete action, with the MP-DQN authors' Platform settings (MpdqnConfig.paper(): the same values as the default).
defaults:
  - mpdqn_paper_schema
  - _self_
