study: mmfp-waving
trial: 14
values:
- 0.3745724607409925
overrides:
  manifold.waving.latent_dim: 6
  manifold.waving.eta: 1.5709267768718984e-06
  manifold.waving.delta: 0.0027017749083230644
  manifold.waving.lr: 0.00031698895085655217
  methods.mmfp.waving.text_dim: 8
  methods.mmfp.waving.gamma: 0.592757920129796
  methods.mmfp.waving.lr: 0.0023288991386261845
  methods.mmfp.waving.velocity_hidden:
  - 512
  - 512
  - 512
# kept on record, not applied (docs/tuning.md, docs/benchmarks.md)
not_applied:
  methods.mmfp.waving.velocity_hidden: >-
    width barely matters in this study (fANOVA importance 0.04; median objective 0.90 at 256 and 512 wide);
    at the full budget, 3 seeds, 256 wide gives seen both-accuracy 98.0 vs 98.3 %, held-out paraphrases
    79.3 vs 74.6 %, jerk 1.27e-4 vs 1.20e-4, for a third of the velocity net's arithmetic per ODE step
