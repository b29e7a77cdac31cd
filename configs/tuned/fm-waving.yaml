study: fm-waving
trial: 23
values:
- 0.7492512865571442
overrides:
  methods.fm.waving.velocity_hidden:
  - 256
  - 256
  - 256
  - 256
  methods.fm.waving.lr: 0.0018966329127858568
  methods.fm.waving.ode_steps: 20
