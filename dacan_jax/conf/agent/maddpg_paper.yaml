# MADDPG exactly as section 10 gives it (tau 0.001, simplex noise, no clipping).
# Every value is the library's (MaddpgConfig.paper() in dacan_jax/agents/maddpg.py); override
# any on the command line (agent.tau=0.01).
defaults:
  - maddpg_paper_schema
  - _self_
