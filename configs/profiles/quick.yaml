# The quick profile: the whole pipeline in minutes, for a smoke run, not for the tables.
#   dvc exp run $(mmfp quick-profile)     # -S profile=quick (and this file's seeds, which dvc.yaml's matrices read)
# "*" stands for every section at that level: methods."*"."*" is every method's default block and each of its
# task blocks, so these budgets win over the task blocks of params.yaml and configs/tuned/ (mmfp/config/overrides.py).
seeds: [0]
manifold:
  "*": {steps: 300}
methods:
  "*":
    "*": {steps: 300}
evaluation:
  n_samples: 20
  classifier: {steps: 300}
