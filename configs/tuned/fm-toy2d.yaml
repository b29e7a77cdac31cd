study: fm-toy2d
trial: 8
values:
- 1.0053724515767473
overrides:
  methods.fm.toy2d.velocity_hidden:
  - 512
  - 512
  - 512
  - 512
  methods.fm.toy2d.lr: 0.0016329320769357784
  methods.fm.toy2d.ode_steps: 10
