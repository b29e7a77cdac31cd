study: mmfp-toy2d
trial: 6
values:
- 0.7447565742434049
overrides:
  manifold.toy2d.latent_dim: 2
  manifold.toy2d.eta: 6.114056485865799e-06
  manifold.toy2d.delta: 0.0029846999797850868
  manifold.toy2d.lr: 0.001986618541763016
  methods.mmfp.toy2d.text_dim: 2
  methods.mmfp.toy2d.gamma: 3.264635677523522
  methods.mmfp.toy2d.lr: 0.0003742998582237652
  methods.mmfp.toy2d.velocity_hidden:
  - 512
  - 512
  - 512
