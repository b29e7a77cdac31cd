study: tcvae-waving
trial: 0
values:
- 0.8785099080156926
overrides:
  methods.tcvae.waving.latent_dim: 5
  methods.tcvae.waving.text_dim: 64
  methods.tcvae.waving.lr: 0.0023382678345482836
  methods.tcvae.waving.encoder_hidden:
  - 512
  - 256
  - 128
  methods.tcvae.waving.decoder_hidden:
  - 128
  - 256
  - 512
  methods.tcvae.waving.beta: 0.7780155576901415
