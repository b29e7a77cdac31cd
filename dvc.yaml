# The whole pipeline: data -> text embeddings -> motion manifolds -> methods -> evaluation -> tables.
# Every stage calls only the `mmfp` CLI. Seeds come from params.yaml (`seeds`).
vars:
  - params.yaml

stages:
  data:
    foreach: [toy2d, pouring, waving]
    do:
      cmd: mmfp data build --task ${item} --out data/${item}
      deps:
        - mmfp/tasks
        - mmfp/plots.py
        - mmfp/datasets.py
      params:
        - tasks.${item}
      outs:
        - data/${item}

  embed:
    foreach: [toy2d, pouring, waving]
    do:
      cmd: mmfp embed --task ${item} --out artifacts/text/${item}.json
      deps:
        - mmfp/text.py
        - mmfp/tasks/textdata/${item}.json
      params:
        - text
      outs:
        - artifacts/text/${item}.json

  classifier:
    foreach: [pouring, waving]
    do:
      cmd: mmfp classifier --task ${item} --out artifacts/classifiers/${item}.pt
      deps:
        - data/${item}
        - mmfp/classifiers.py
        - mmfp/representation.py
      params:
        - evaluation.classifier
      outs:
        - artifacts/classifiers/${item}.pt

  manifold:
    matrix:
      task: [toy2d, pouring, waving]
      seed: ${seeds}
    cmd: >-
      mmfp train-manifold --task ${item.task} --seed ${item.seed} --no-progress
      --out artifacts/manifolds/${item.task}/seed${item.seed}.pt
    deps:
      - data/${item.task}
      - mmfp/manifold.py
      - mmfp/representation.py
      - mmfp/geometry.py
      - mmfp/nets.py
      - mmfp/training.py
    params:
      - threads
      - tasks.${item.task}
      - manifold.default
      - manifold.${item.task}
    outs:
      - artifacts/manifolds/${item.task}/seed${item.seed}.pt

  train_mmfp:
    matrix:
      task: [toy2d, pouring, waving]
      seed: ${seeds}
    cmd: >-
      mmfp train --task ${item.task} --method mmfp --seed ${item.seed} --no-progress
      --manifold artifacts/manifolds/${item.task}/seed${item.seed}.pt
      --out artifacts/models/${item.task}/mmfp/seed${item.seed}.pt
    deps:
      - artifacts/manifolds/${item.task}/seed${item.seed}.pt
      - artifacts/text/${item.task}.json
      - mmfp/latent_flow.py
      - mmfp/primitive.py
      - mmfp/flow.py
    params:
      - threads
      - text
      - tasks.${item.task}
      - manifold.default
      - manifold.${item.task}
      - methods.mmfp.default
      - methods.mmfp.${item.task}
    outs:
      - artifacts/models/${item.task}/mmfp/seed${item.seed}.pt

  train_mmfp_noreg:
    matrix:
      task: [pouring, waving]
      seed: ${seeds}
    cmd: >-
      mmfp train --task ${item.task} --method mmfp_noreg --seed ${item.seed} --no-progress
      --manifold artifacts/manifolds/${item.task}/seed${item.seed}.pt
      --out artifacts/models/${item.task}/mmfp_noreg/seed${item.seed}.pt
    deps:
      - artifacts/manifolds/${item.task}/seed${item.seed}.pt
      - artifacts/text/${item.task}.json
      - mmfp/latent_flow.py
      - mmfp/primitive.py
      - mmfp/flow.py
    params:
      - threads
      - text
      - tasks.${item.task}
      - manifold.default
      - manifold.${item.task}
      - methods.mmfp.default
      - methods.mmfp.${item.task}
    outs:
      - artifacts/models/${item.task}/mmfp_noreg/seed${item.seed}.pt

  # ---- baselines (one file each in baselines/) ----
  train_latent_diffusion:
    matrix:
      method: [mmp_diffusion_ve, mmp_diffusion_vp1, mmp_diffusion_vp2]
      seed: ${seeds}
    cmd: >-
      mmfp train --task toy2d --method ${item.method} --seed ${item.seed} --no-progress
      --manifold artifacts/manifolds/toy2d/seed${item.seed}.pt
      --out artifacts/models/toy2d/${item.method}/seed${item.seed}.pt
    deps:
      - artifacts/manifolds/toy2d/seed${item.seed}.pt
      - artifacts/text/toy2d.json
      - baselines/latent_diffusion.py
      - mmfp/latent_flow.py
      - mmfp/flow.py
    params:
      - threads
      - text
      - tasks.toy2d
      - manifold.default
      - manifold.toy2d
      - methods.mmp_diffusion.default
      - methods.mmp_diffusion.toy2d
    outs:
      - artifacts/models/toy2d/${item.method}/seed${item.seed}.pt

  train_baseline_pouring:
    matrix:
      method: [ddpm, rfm, tcvae, mmp]
      seed: ${seeds}
    cmd: >-
      mmfp train --task pouring --method ${item.method} --seed ${item.seed} --no-progress
      --out artifacts/models/pouring/${item.method}/seed${item.seed}.pt
    deps:
      - data/pouring
      - artifacts/text/pouring.json
      - baselines/${item.method}.py
    params:
      - threads
      - text
      - tasks.pouring
      - methods.${item.method}.default
      - methods.${item.method}.pouring
    outs:
      - artifacts/models/pouring/${item.method}/seed${item.seed}.pt

  train_baseline_waving:
    matrix:
      method: [ddpm, fm, tcvae, mmp]
      seed: ${seeds}
    cmd: >-
      mmfp train --task waving --method ${item.method} --seed ${item.seed} --no-progress
      --out artifacts/models/waving/${item.method}/seed${item.seed}.pt
    deps:
      - data/waving
      - artifacts/text/waving.json
      - baselines/${item.method}.py
    params:
      - threads
      - text
      - tasks.waving
      - methods.${item.method}.default
      - methods.${item.method}.waving
    outs:
      - artifacts/models/waving/${item.method}/seed${item.seed}.pt

  # ---- evaluation: one metrics JSON per (task, method, seed) ----
  train_baseline_toy2d:
    matrix:
      method: [ddpm, fm, tcvae, mmp]
      seed: ${seeds}
    cmd: >-
      mmfp train --task toy2d --method ${item.method} --seed ${item.seed} --no-progress
      --out artifacts/models/toy2d/${item.method}/seed${item.seed}.pt
    deps:
      - data/toy2d
      - artifacts/text/toy2d.json
      - baselines/${item.method}.py
    params:
      - threads
      - text
      - tasks.toy2d
      - methods.${item.method}.default
      - methods.${item.method}.toy2d
    outs:
      - artifacts/models/toy2d/${item.method}/seed${item.seed}.pt

  # ---- evaluation: one metrics JSON per (task, method, seed) ----
  evaluate_toy2d:
    matrix:
      method: ${pipeline.methods.toy2d}
      seed: ${seeds}
    cmd: >-
      mmfp evaluate --task toy2d --method ${item.method} --no-progress
      --checkpoint artifacts/models/toy2d/${item.method}/seed${item.seed}.pt
      --out metrics/toy2d/${item.method}/seed${item.seed}.json
    deps:
      - artifacts/models/toy2d/${item.method}/seed${item.seed}.pt
      - mmfp/evaluate.py
      - mmfp/metrics.py
    params:
      - evaluation
      - tasks.toy2d
    metrics:   # in git (small): the tables can be rebuilt from a clone without the DVC cache
      - metrics/toy2d/${item.method}/seed${item.seed}.json:
          cache: false

  evaluate_pouring:
    matrix:
      method: ${pipeline.methods.pouring}
      seed: ${seeds}
    cmd: >-
      mmfp evaluate --task pouring --method ${item.method} --no-progress
      --checkpoint artifacts/models/pouring/${item.method}/seed${item.seed}.pt
      --out metrics/pouring/${item.method}/seed${item.seed}.json
    deps:
      - artifacts/models/pouring/${item.method}/seed${item.seed}.pt
      - mmfp/evaluate.py
      - mmfp/metrics.py
      - mmfp/classifiers.py
      - artifacts/classifiers/pouring.pt
      - mmfp/ik.py
    params:
      - evaluation
      - tasks.pouring
      - ik
    metrics:   # in git (small): the tables can be rebuilt from a clone without the DVC cache
      - metrics/pouring/${item.method}/seed${item.seed}.json:
          cache: false

  evaluate_waving:
    matrix:
      method: ${pipeline.methods.waving}
      seed: ${seeds}
    cmd: >-
      mmfp evaluate --task waving --method ${item.method} --no-progress
      --checkpoint artifacts/models/waving/${item.method}/seed${item.seed}.pt
      --out metrics/waving/${item.method}/seed${item.seed}.json
    deps:
      - artifacts/models/waving/${item.method}/seed${item.seed}.pt
      - mmfp/evaluate.py
      - mmfp/metrics.py
      - mmfp/classifiers.py
      - artifacts/classifiers/waving.pt
    params:
      - evaluation
      - tasks.waving
    metrics:   # in git (small): the tables can be rebuilt from a clone without the DVC cache
      - metrics/waving/${item.method}/seed${item.seed}.json:
          cache: false

  report:
    foreach: [toy2d, pouring, waving]
    do:
      cmd: mmfp report --task ${item} --metrics-dir metrics --out reports/tables
      deps:
        - metrics/${item}
        - mmfp/report.py
        - mmfp/paper.py
      outs:
        - reports/tables/${item}.md:
            cache: false
        - reports/tables/${item}.tex:
            cache: false
        - reports/tables/${item}.csv:
            cache: false

  figures:
    foreach: [toy2d, pouring, waving]
    do:
      cmd: mmfp figures --task ${item} --models artifacts/models/${item} --out reports/figures/${item}
      deps:
        - artifacts/models/${item}
        - mmfp/figures.py
      outs:
        - reports/figures/${item}/comparison.png:
            cache: false
        - reports/figures/${item}/mmfp_latent_and_text.png:
            cache: false
        - reports/figures/${item}/mmfp_latent_samples.png:
            cache: false
        - reports/figures/${item}/mmfp_flow_evolution.png:
            cache: false
