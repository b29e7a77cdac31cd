study: mmp-waving
trial: 28
values:
- 1.0060929747733107
overrides:
  methods.mmp.waving.latent_dim: 6
  methods.mmp.waving.text_dim: 32
  methods.mmp.waving.lr: 0.0016224004793958457
  methods.mmp.waving.encoder_hidden:
  - 512
  - 256
  - 128
  methods.mmp.waving.decoder_hidden:
  - 128
  - 256
  - 512
  methods.mmp.waving.gmm_components: 7
