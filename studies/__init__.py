"""Optuna study definitions, one module per method family (see mmfp.tuning.definitions and mmfp.tuning.space).

``best/NAME.yaml``: each study's best trial (``mmfp study best NAME``); ``configs/tuned/NAME.yaml`` is the copy
that the pipeline applies (``--apply``). Why each best was or was not applied: docs/tuning.md.
"""
