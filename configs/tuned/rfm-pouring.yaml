study: rfm-pouring
trial: 21
values:
- 0.5507946284574489
overrides:
  methods.rfm.pouring.velocity_hidden:
  - 512
  - 512
  methods.rfm.pouring.lr: 0.0010582864425526274
  methods.rfm.pouring.ode_steps: 40
