study: tcvae-pouring
trial: 1
values:
- 0.6991661456715224
overrides:
  methods.tcvae.pouring.latent_dim: 4
  methods.tcvae.pouring.text_dim: 32
  methods.tcvae.pouring.lr: 0.00031429657773259553
  methods.tcvae.pouring.encoder_hidden:
  - 512
  - 256
  - 128
  methods.tcvae.pouring.decoder_hidden:
  - 128
  - 256
  - 512
  methods.tcvae.pouring.beta: 0.31467304061660045
