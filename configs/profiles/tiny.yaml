# The tiny profile of the test suite (tests/conftest.py `tiny_params_file`): budgets of seconds and small nets.
# A wildcard key only reaches the blocks whose default has it (velocity_hidden: the flow methods; hidden: DDPM).
manifold:
  "*": {steps: 30, steps_per_epoch: 10, encoder_hidden: [32], decoder_hidden: [32]}
methods:
  "*":
    "*":
      steps: 30
      steps_per_epoch: 10
      text_hidden: [16]
      velocity_hidden: [32, 32]
      ode_steps: 4
      encoder_hidden: [32]
      decoder_hidden: [32]
      hidden: [32, 32]
      diffusion_steps: 10
text:
  finetune: {enabled: false}   # the fine-tuning has its own tests (tests/text/test_finetune.py)
evaluation:
  n_samples: 8
  classifier: {steps: 20, n_test: 50}
tasks:
  "*": {generated_paraphrases: 12}
sampling:
  max_redraws: 0   # tiny models draw few valid paths; the redraw guard has its own tests
