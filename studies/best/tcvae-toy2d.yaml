study: tcvae-toy2d
trial: 19
values:
- 0.9478986580741482
overrides:
  methods.tcvae.toy2d.latent_dim: 3
  methods.tcvae.toy2d.text_dim: 128
  methods.tcvae.toy2d.lr: 0.0012026561999626249
  methods.tcvae.toy2d.encoder_hidden:
  - 256
  - 256
  - 128
  methods.tcvae.toy2d.decoder_hidden:
  - 128
  - 256
  - 256
  methods.tcvae.toy2d.beta: 0.008929792384336386
