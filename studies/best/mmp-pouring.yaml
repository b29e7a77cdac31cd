study: mmp-pouring
trial: 4
values:
- 0.9934007620464911
overrides:
  methods.mmp.pouring.latent_dim: 6
  methods.mmp.pouring.text_dim: 128
  methods.mmp.pouring.lr: 0.00034462495812955847
  methods.mmp.pouring.encoder_hidden:
  - 512
  - 256
  - 128
  methods.mmp.pouring.decoder_hidden:
  - 128
  - 256
  - 512
  methods.mmp.pouring.gmm_components: 12
