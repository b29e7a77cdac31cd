study: mmp-pouring
trial: 12
values:
- 0.9882208845159122
overrides:
  methods.mmp.pouring.latent_dim: 5
  methods.mmp.pouring.text_dim: 32
  methods.mmp.pouring.lr: 0.0024890351905251357
  methods.mmp.pouring.encoder_hidden:
  - 512
  - 256
  - 128
  methods.mmp.pouring.decoder_hidden:
  - 128
  - 256
  - 512
  methods.mmp.pouring.gmm_components: 9
