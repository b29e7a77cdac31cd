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
