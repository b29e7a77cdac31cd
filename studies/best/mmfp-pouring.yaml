study: mmfp-pouring
trial: 1
values:
- 0.2056754004665096
overrides:
  manifold.pouring.latent_dim: 6
  manifold.pouring.eta: 1.92373050965465e-06
  manifold.pouring.delta: 0.00022310905607443037
  manifold.pouring.lr: 0.00031429657773259553
  methods.mmfp.pouring.text_dim: 7
  methods.mmfp.pouring.gamma: 2.1600820741402047
  methods.mmfp.pouring.lr: 0.002223992933390404
  methods.mmfp.pouring.velocity_hidden:
  - 128
  - 128
  - 128
