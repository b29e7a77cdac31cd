"""Baselines of the MMFP paper, one file each behind the one interface (:mod:`mmfp.methods.base`).

They are listed by name in :mod:`mmfp.methods.registry`; importing this package imports none of them.
"""
