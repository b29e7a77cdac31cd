study: ddpm-waving
trial: 0
values:
- 0.8015673002715322
overrides:
  methods.ddpm.waving.hidden:
  - 512
  - 512
  - 512
  - 512
  methods.ddpm.waving.lr: 0.002124126377278103
  methods.ddpm.waving.diffusion_steps: 100
