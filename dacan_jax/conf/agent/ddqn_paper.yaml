# DDQN exactly as section 10 gives it (no gradient clipping).
# Every value is the library's (DdqnConfig.paper() in dacan_jax/agents/ddqn.py); override
# any on the command line (agent.tau=0.01).
defaults:
  - ddqn_paper_schema
  - _self_
