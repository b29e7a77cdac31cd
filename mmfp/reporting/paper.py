"""The MMFP paper's reported numbers (Tables I-III), for the "paper" column of our tables.

MMD values as printed; accuracies converted from % to fractions. Missing entries are absent.
"""

from __future__ import annotations

_L = ("level 1", "level 2", "level 3")


def _row(mmd, robust, acc, acc_names):
    out = {"mmd": dict(zip(_L, mmd)), "accuracy": {k: v / 100 for k, v in zip(acc_names, acc)}}
    if robust is not None:
        out["robust_mmd"] = dict(zip(_L, robust))
    return out


_POUR = ("style", "direction", "both")
_WAVE = ("direction", "style", "both")

PAPER: dict[str, dict[str, dict[str, dict[str, float]]]] = {
    "toy2d": {
        "mmp_diffusion_ve": _row((0.075, 0.007), None, (100, 94.6), ("path", "passage")),
        "mmp_diffusion_vp1": _row((0.073, 0.003), None, (100, 95.0), ("path", "passage")),
        "mmp_diffusion_vp2": _row((0.030, 0.055), None, (94.3, 81.0), ("path", "passage")),
        "mmfp": _row((0.025, 0.004), None, (100, 99.8), ("path", "passage")),
    },
    "pouring": {
        "ddpm": _row((0.398, 0.484, 1.306), (0.400, 0.486, 1.304), (50.5, 20.0, 10.2), _POUR),
        "rfm": _row((0.411, 0.431, 0.778), (0.413, 0.425, 1.127), (87.0, 36.4, 30.8), _POUR),
        "tcvae": _row((0.117, 0.211, 0.824), (0.131, 0.191, 1.041), (52.0, 25.4, 15.3), _POUR),
        "mmp": _row((0.045, 0.115, 0.950), (0.055, 0.112, 0.970), (47.5, 19.6, 9.3), _POUR),
        "mmfp_noreg": _row((0.055, 0.114, 0.009), (0.056, 0.097, 0.096), (98.5, 93.2, 99.9), _POUR),
        "mmfp": _row((0.042, 0.093, 0.007), (0.052, 0.094, 0.016), (99.0, 92.6, 99.9), _POUR),
    },
    "waving": {
        "ddpm": _row((0.425, 0.542, 0.831), (0.427, 0.542, 0.831), (18.4, 29.3, 4.1), _WAVE),
        "fm": _row((0.211, 0.368, 0.646), (0.215, 0.384, 0.671), (99.6, 88.7, 91.1), _WAVE),
        "tcvae": _row((0.269, 0.581, 0.833), (0.294, 0.606, 0.865), (25.6, 57.3, 10.7), _WAVE),
        "mmp": _row((0.013, 0.369, 0.772), (0.016, 0.355, 0.750), (19.2, 30.7, 6.5), _WAVE),
        "mmfp_noreg": _row((0.020, 0.037, 0.006), (0.024, 0.046, 0.021), (99.8, 98.7, 99.7), _WAVE),
        "mmfp": _row((0.016, 0.040, 0.004), (0.022, 0.040, 0.005), (100, 97.7, 100), _WAVE),
    },
}


DISPLAY_NAMES = {
    "mmp_diffusion_ve": "MMP + Diffusion-VE",
    "mmp_diffusion_vp1": "MMP + Diffusion-VP-1",
    "mmp_diffusion_vp2": "MMP + Diffusion-VP-2",
    "ddpm": "DDPM",
    "fm": "FM",
    "rfm": "RFM",
    "tcvae": "TCVAE",
    "mmp": "MMP",
    "mmfp_noreg": "MMFP w/o reg",
    "mmfp": "MMFP",
}


def table_rows(task: str) -> list[str]:
    """The methods the paper reports for a task, in its order (none for a task that is not in the paper)."""
    return list(PAPER.get(task, {}))


def paper_value(task: str, method: str, metric: str, column: str) -> float | None:
    return PAPER.get(task, {}).get(method, {}).get(metric, {}).get(column)
