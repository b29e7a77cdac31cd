"""TCVAE and MMP (conditional decoders): latent and text dims, KL weight / GMM size, widths, lr."""

from __future__ import annotations

from mmfp.tuning.study import StudyDefinition, register_study


def _space(method: str, task: str):
    def suggest(trial) -> dict:
        width = trial.suggest_categorical("width", [256, 512])
        out = {
            f"methods.{method}.{task}.latent_dim": trial.suggest_int("latent_dim", 2, 6),
            f"methods.{method}.{task}.text_dim": trial.suggest_categorical("text_dim", [16, 32, 64, 128]),
            f"methods.{method}.{task}.lr": trial.suggest_float("lr", 3e-4, 3e-3, log=True),
            f"methods.{method}.{task}.encoder_hidden": [width, 256, 128],
            f"methods.{method}.{task}.decoder_hidden": [128, 256, width],
        }
        if method == "tcvae":
            out[f"methods.tcvae.{task}.beta"] = trial.suggest_float("beta", 1e-3, 1.0, log=True)
        else:
            out[f"methods.mmp.{task}.gmm_components"] = trial.suggest_int("gmm_components", 2, 16)
        return out

    return suggest


for _method in ("tcvae", "mmp"):
    for _task in ("toy2d", "pouring", "waving"):
        register_study(StudyDefinition(name=f"{_method}-{_task}", task=_task, method=_method,
                                       suggest=_space(_method, _task),
                                       budget={f"methods.{_method}.{_task}.steps": 1500}, n_trials=30,
                                       prune_monitor="val/recon"))  # val/loss weighs in beta / the latent terms
