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
# kept on record, not applied (docs/tuning.md, docs/benchmarks.md)
not_applied:
  methods.rfm.pouring.ode_steps: >-
    the study's ODE steps barely matter (fANOVA importance 0.04); on the trained models, 3 seeds, 20 midpoint steps
    (the default) give every table metric as 40 do or lower (MMD L3 8.6e-4 -> 8.0e-4, robust both-accuracy 96.9 %
    either way, jerk 2.85e-3 -> 2.78e-3, IK ok 86.5 -> 85.3 %) for half of the evaluation's arithmetic
