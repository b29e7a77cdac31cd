"""Optuna study definitions, one module per method family (see mmfp.study)."""
