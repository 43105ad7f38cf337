# NNC exactly as section 10 gives it (tau 0.001, simplex noise, no clipping).
# Every value is the library's (NncConfig.paper() in dacan_jax/agents/nnc.py); override
# any on the command line (agent.tau=0.01).
defaults:
  - nnc_paper_schema
  - _self_
