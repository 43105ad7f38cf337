# DACAN with the defaults that learn; every departure from section 10 is in the README's Faithfulness.
# Every value is the library's (DacanConfig() in dacan_jax/agents/dacan.py, with the
# paper's value beside each that differs); override any on the command line (agent.tau=0.01).
defaults:
  - dacan_schema
  - _self_
