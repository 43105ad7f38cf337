defaults:
  - base_config
  - experiment: defend_the_center
  - agent: dacan
  - _self_

hydra:
  run:
    dir: runs/${hydra:runtime.choices.experiment}/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
