defaults:
  - base_config
  - experiment: defend_the_center
  - agent: dacan
  # an agent's settings for one experiment (its widths on state vectors), where experiment_agent/ has them
  - optional experiment_agent: ${experiment}_${agent}
  - _self_

hydra:
  run:
    dir: runs/${hydra:runtime.choices.experiment}/${now:%Y-%m-%d_%H-%M-%S}
  # -m: each job in runs/multirun/<its overrides>, e.g. runs/multirun/agent=ddqn,seed=1; the budget is left out of
  # the name, so rerunning the grid with a larger train.total_steps (or train.total_episodes) extends its runs.
  sweep:
    dir: runs/multirun
    subdir: ${hydra:job.override_dirname}
  job:
    chdir: false
    config:
      override_dirname:
        exclude_keys: [train.total_steps, train.total_episodes, hydra.sweep.dir]
