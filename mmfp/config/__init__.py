"""Params: every number that matters, composed from layers (see :mod:`mmfp.config.compose`).

``load_params(path=None, overrides=None)`` gives a :class:`Params` (a dict of sections with ``.root`` and
``.layers``); :mod:`mmfp.config.overrides` is the one dotted-key implementation (``--set``, tuned files,
profiles, study budgets and trials); :mod:`mmfp.config.sections` reads sections and merged task blocks;
:mod:`mmfp.config.typed` turns a block into a dataclass.
"""

from mmfp.config.compose import (NO_PROFILE, PROFILE_ENV, PROFILE_KEY, PROFILES_DIR, REPO_ROOT, TUNED_DIR, Params,
                                 default_params_path, load_params, profile_file, profile_flags, profile_names, read_mapping,
                                 tuned_files)
from mmfp.config.overrides import WILDCARD, Assignment, parse_assignment
from mmfp.config.overrides import apply as apply_overrides
from mmfp.config.overrides import get as get_value
from mmfp.config.sections import merged_section, params_hash, params_root, resolve_path, section
from mmfp.config.typed import coerce, from_mapping

__all__ = [
    "NO_PROFILE", "PROFILE_ENV", "PROFILE_KEY", "PROFILES_DIR", "REPO_ROOT", "TUNED_DIR", "WILDCARD", "Assignment",
    "Params", "apply_overrides", "coerce", "default_params_path", "from_mapping", "get_value", "load_params",
    "merged_section", "params_hash", "params_root", "parse_assignment", "profile_file", "profile_flags", "profile_names",
    "read_mapping", "resolve_path", "section", "tuned_files",
]
