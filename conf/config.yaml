# pharmapick training configuration. Compose with groups, e.g.
#   python train.py algo=self_ddpg env=multi_drug robot=gantry noise=default detector=learned randomization=standard logger=csv
# (the defaults: the image-only pipeline on a randomized, calibrated cell; detector=oracle randomization=none is the
# clean cell of the paper's reproduction, experiment=paper)
# The typed schema (every field documented) is pharmapick/training/config.py.
defaults:
  - train_schema
  - algo: self_ddpg
  - env: multi_drug
  - catalogue: paper
  - robot: gantry
  - noise: default
  - detector: learned
  - randomization: standard
  - faults: none
  - logger: csv
  - experiment: null
  - _self_

seed: 0

hydra:
  run:
    dir: outputs/train/${now:%Y-%m-%d}/${now:%H-%M-%S}_${algo.name}_${env.scene.name}_s${seed}
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}_${algo.name}_${env.scene.name}_s${seed}
  job:
    chdir: false
  help:
    app_name: pharmapick
