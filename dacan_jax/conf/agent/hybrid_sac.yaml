# Hybrid SAC (Delalleau et al. 2019): twin critics, softmax + squashed Gaussian policy, two auto-tuned temperatures.
# Every value is the library's (HybridSacConfig() in dacan_jax/agents/hybrid_sac.py, with the
# paper's value beside each that differs); override any on the command line (agent.tau=0.01).
defaults:
  - hybrid_sac_schema
  - _self_
