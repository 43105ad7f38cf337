# Hybrid SAC with SAC's values and no gradient clipping.
# Every value is the library's (HybridSacConfig.paper() in dacan_jax/agents/hybrid_sac.py); override
# any on the command line (agent.tau=0.01).
defaults:
  - hybrid_sac_paper_schema
  - _self_
