# DACAN exactly as section 10 gives it (learning rate 1e-7, tau 0.001, simplex noise, no clipping).
# Every value is the library's (DacanConfig.paper() in dacan_jax/agents/dacan.py); override
# any on the command line (agent.tau=0.01).
defaults:
  - dacan_paper_schema
  - _self_
