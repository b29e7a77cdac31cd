# The quick profile: the whole pipeline in minutes, for a smoke run, not for the tables.
#   mmfp quick-check     # in a workspace of its own (.cache/quick-check): the repository's results are not touched
# "*" stands for every section at that level: methods."*"."*" is every method's default block and each of its
# task blocks, so these budgets win over the task blocks of params.yaml and configs/tuned/ (mmfp/config/overrides.py).
# Every stage runs every code path of the full run, on budgets that only show it works: 100 optimiser steps
# (one logged epoch), a few solver steps, 10 samples a text.
seeds: [0]
manifold:
  "*": {steps: 100}
methods:
  "*":
    # fewer solver steps: evaluation of the trajectory-space baselines (10 samples x 180 pouring texts through a
    # 512-wide net per step) is what the quick check spends most on
    "*": {steps: 100, ode_steps: 4, diffusion_steps: 10}
  # the full run samples pouring DDPM on a respaced chain (50 of its 100 steps): 5 of the quick profile's 10 here
  ddpm: {pouring: {sample_steps: 5}}
text:
  finetune: {max_steps: 5}    # a few steps of the text encoder's fine-tuning (the full run: 2 epochs)
evaluation:
  n_samples: 10
  classifier: {steps: 100}
ik:
  samples_per_text: 2          # bottle trajectories followed by inverse kinematics per level-3 text (full run: 10)
tasks:
  "*": {generated_paraphrases: 4}    # fewer phrasebook paraphrases to fine-tune on and embed (the full set: 120 per text)
