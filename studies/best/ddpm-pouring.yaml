study: ddpm-pouring
trial: 11
values:
- 0.6536970440307389
overrides:
  methods.ddpm.pouring.hidden:
  - 512
  - 512
  - 512
  methods.ddpm.pouring.lr: 0.0024312498770964835
  methods.ddpm.pouring.diffusion_steps: 50
