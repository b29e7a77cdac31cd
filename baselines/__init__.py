"""Baselines of the MMFP paper, each behind the one interface (see mmfp.interface)."""
