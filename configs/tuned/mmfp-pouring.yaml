study: mmfp-pouring
trial: 25
values:
- 0.13460998956809397
overrides:
  manifold.pouring.latent_dim: 6
  manifold.pouring.eta: 0.00019121153371190176
  manifold.pouring.delta: 0.0001071478496120077
  manifold.pouring.lr: 0.00036858315373745106
  methods.mmfp.pouring.text_dim: 7
  methods.mmfp.pouring.gamma: 0.5575356601633531
  methods.mmfp.pouring.lr: 0.0024828983274506286
  methods.mmfp.pouring.velocity_hidden:
  - 128
  - 128
  - 128
