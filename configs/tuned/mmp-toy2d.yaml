study: mmp-toy2d
trial: 24
values:
- 0.5987527328009637
overrides:
  methods.mmp.toy2d.latent_dim: 4
  methods.mmp.toy2d.text_dim: 16
  methods.mmp.toy2d.lr: 0.0006078438029433917
  methods.mmp.toy2d.encoder_hidden:
  - 512
  - 256
  - 128
  methods.mmp.toy2d.decoder_hidden:
  - 128
  - 256
  - 512
  methods.mmp.toy2d.gmm_components: 15
