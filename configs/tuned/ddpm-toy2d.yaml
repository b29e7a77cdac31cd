study: ddpm-toy2d
trial: 12
values:
- 0.9239350275054934
overrides:
  methods.ddpm.toy2d.hidden:
  - 512
  - 512
  - 512
  methods.ddpm.toy2d.lr: 0.0025047816768339636
  methods.ddpm.toy2d.diffusion_steps: 50
