study: mmfp-toy2d
trial: 10
values:
- 0.7280373074675092
overrides:
  manifold.toy2d.latent_dim: 4
  manifold.toy2d.eta: 0.0032824943490706855
  manifold.toy2d.delta: 0.011951588489314434
  manifold.toy2d.lr: 0.0018414693515180533
  methods.mmfp.toy2d.text_dim: 2
  methods.mmfp.toy2d.gamma: 0.25479439006767424
  methods.mmfp.toy2d.lr: 0.0015419086382781454
  methods.mmfp.toy2d.velocity_hidden:
  - 512
  - 512
  - 512
