"""Optuna tuning: study definitions and search spaces (:mod:`~mmfp.tuning.definitions`,
:mod:`~mmfp.tuning.space`; the studies themselves are in ``studies/``), storage (:mod:`~mmfp.tuning.storage`),
one trial's params and objective (:mod:`~mmfp.tuning.objective`), running studies and applying their best
trials (:mod:`~mmfp.tuning.orchestration`), orphaned trials (:mod:`~mmfp.tuning.recovery`), and pictures
(:mod:`~mmfp.tuning.plots`)."""
