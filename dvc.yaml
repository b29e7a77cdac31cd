# The whole pipeline: resolve -> data -> text encoders -> text embeddings -> scorers -> motion manifolds -> methods
# -> evaluation -> tables and figures. Every stage calls only the `mmfp` CLI. What it builds comes from params.yaml:
# `pipeline.tasks`, `pipeline.models` and `pipeline.latent_models` (TASK/METHOD entries; `mmfp pipeline check`
# validates them) and `seeds`. Adding a task or a method is an edit of those lists, not of this file.
#
# Dependencies. `resolve` reads the whole composed config (params.yaml and configs/) and the code folders, and
# writes for every stage below one small JSON, artifacts/resolved/<task>/<stage or method>.json: the config the
# stage reads, the hashes of its task's input files and a fingerprint of the source files in the import closure
# of the modules it runs (mmfp/pipeline/resolve.py). Each later stage depends on its JSON and on the data it
# reads, so it is stale exactly when something it reads changed (`dvc status` says which).
#
# TASK/METHOD entries: DVC's interpolation cannot split a string, so the commands split it with the shell
# ($(dirname toy2d/ddpm) = toy2d, $(basename toy2d/ddpm) = ddpm), and a dep names a task's own file through
# TASK/METHOD/.. , which DVC normalises (data/toy2d/ddpm/.. is data/toy2d).
vars:
  - params.yaml

stages:
  resolve:
    cmd: mmfp pipeline resolve --out artifacts/resolved
    deps:
      - mmfp
      - baselines
      - studies
      - configs
      - user_tasks
    params:
      - params.yaml:
    outs:
      - artifacts/resolved

  data:
    foreach: ${pipeline.tasks}
    do:
      cmd: mmfp data build --task ${item} --out data/${item}
      deps:
        - artifacts/resolved/${item}/data.json
      outs:
        - data/${item}

  # the task's text encoder: Sentence-BERT fine-tuned on the task's training sentences (text.finetune), or a
  # record that the frozen model is used; every later stage reads the task's texts through it
  text_encoder:
    foreach: ${pipeline.tasks}
    do:
      cmd: mmfp text finetune --task ${item} --no-progress --out artifacts/text/${item}/encoder
      deps:
        - artifacts/resolved/${item}/text_encoder.json
      outs:
        - artifacts/text/${item}/encoder

  embed:
    foreach: ${pipeline.tasks}
    do:
      cmd: mmfp embed --task ${item} --out artifacts/text/${item}/summary.json
      deps:
        - artifacts/resolved/${item}/embed.json
        - artifacts/text/${item}/encoder
      outs:
        - artifacts/text/${item}/summary.json

  # attribute classifiers; a task scored geometrically (toy2d) gets a small scorer record, so every task has one
  classifier:
    foreach: ${pipeline.tasks}
    do:
      cmd: mmfp classifier --task ${item} --out artifacts/classifiers/${item}/scorer.pt
      deps:
        - artifacts/resolved/${item}/classifier.json
        - data/${item}
      outs:
        - artifacts/classifiers/${item}/scorer.pt

  # stage 1 of the two-stage methods: one motion manifold per task and seed
  manifold:
    matrix:
      task: ${pipeline.tasks}
      seed: ${seeds}
    cmd: >-
      mmfp train-manifold --task ${item.task} --seed ${item.seed} --no-progress
      --out artifacts/manifolds/${item.task}/seed${item.seed}.pt
    deps:
      - artifacts/resolved/${item.task}/manifold.json
      - data/${item.task}
    outs:
      - artifacts/manifolds/${item.task}/seed${item.seed}.pt

  # one-stage methods (pipeline.models)
  train:
    matrix:
      model: ${pipeline.models}
      seed: ${seeds}
    cmd: >-
      mmfp train --task $(dirname ${item.model}) --method $(basename ${item.model}) --seed ${item.seed} --no-progress
      --out artifacts/models/${item.model}/seed${item.seed}.pt
    deps:
      - artifacts/resolved/${item.model}.json
      - data/${item.model}/..
      - artifacts/text/${item.model}/../summary.json
      - artifacts/text/${item.model}/../encoder
    outs:
      - artifacts/models/${item.model}/seed${item.seed}.pt

  # two-stage methods (pipeline.latent_models), on the task's motion manifold of the same seed
  train_latent:
    matrix:
      model: ${pipeline.latent_models}
      seed: ${seeds}
    cmd: >-
      mmfp train --task $(dirname ${item.model}) --method $(basename ${item.model}) --seed ${item.seed} --no-progress
      --manifold artifacts/manifolds/$(dirname ${item.model})/seed${item.seed}.pt
      --out artifacts/models/${item.model}/seed${item.seed}.pt
    deps:
      - artifacts/resolved/${item.model}.json
      - artifacts/manifolds/${item.model}/../seed${item.seed}.pt
      - artifacts/text/${item.model}/../summary.json
      - artifacts/text/${item.model}/../encoder
    outs:
      - artifacts/models/${item.model}/seed${item.seed}.pt

  # ---- evaluation: one metrics JSON per (task, method, seed) ----
  evaluate:
    matrix:
      model: ${pipeline.models}
      seed: ${seeds}
    cmd: &evaluate_cmd >-
      mmfp evaluate --task $(dirname ${item.model}) --method $(basename ${item.model}) --no-progress
      --checkpoint artifacts/models/${item.model}/seed${item.seed}.pt
      --out metrics/${item.model}/seed${item.seed}.json
    deps: &evaluate_deps
      - artifacts/resolved/${item.model}/../evaluate.json
      - artifacts/models/${item.model}/seed${item.seed}.pt
      - artifacts/classifiers/${item.model}/../scorer.pt
      - artifacts/text/${item.model}/../encoder
    metrics: &evaluate_metrics  # in git (small): the tables can be rebuilt from a clone without the DVC cache
      - metrics/${item.model}/seed${item.seed}.json:
          cache: false

  evaluate_latent:
    matrix:
      model: ${pipeline.latent_models}
      seed: ${seeds}
    cmd: *evaluate_cmd
    deps: *evaluate_deps
    metrics: *evaluate_metrics

  # ---- tables and figures per task; rows: the task's entries of pipeline.models and pipeline.latent_models ----
  report:
    foreach: ${pipeline.tasks}
    do:
      cmd: mmfp report --task ${item} --metrics-dir metrics --out reports/tables
      deps:
        - artifacts/resolved/${item}/report.json
        - metrics/${item}
      outs:
        - reports/tables/${item}.md:
            cache: false
        - reports/tables/${item}.tex:
            cache: false
        - reports/tables/${item}.csv:
            cache: false

  figures:
    foreach: ${pipeline.tasks}
    do:
      cmd: mmfp figures --task ${item} --models artifacts/models/${item} --out reports/figures/${item}
      deps:
        - artifacts/resolved/${item}/figures.json
        - artifacts/models/${item}
        - artifacts/text/${item}/encoder
      # plots (images), not plain outs: in git (the README shows them) and still in DVC's run-cache, which keeps no
      # stage with plain uncached outs; `dvc plots show` renders them
      plots:
        - reports/figures/${item}/comparison.png:
            cache: false
        - reports/figures/${item}/mmfp_latent_and_text.png:
            cache: false
        - reports/figures/${item}/mmfp_latent_samples.png:
            cache: false
        - reports/figures/${item}/mmfp_flow_evolution.png:
            cache: false
