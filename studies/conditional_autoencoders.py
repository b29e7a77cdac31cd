"""TCVAE and MMP (conditional decoders): latent and text dims, KL weight / GMM size, widths, lr."""

from __future__ import annotations

from mmfp.tuning.definitions import StudyDefinition, register_study
from mmfp.tuning.space import Choice, Float, Int, SearchSpace

COMMON = {  # suggested in this order, then the method's own parameter
    "width": Choice(256, 512),
    "latent_dim": Int(2, 6),
    "text_dim": Choice(16, 32, 64, 128),
    "lr": Float(3e-4, 3e-3, log=True),
}
OWN = {"tcvae": {"beta": Float(1e-3, 1.0, log=True)}, "mmp": {"gmm_components": Int(2, 16)}}
TRIAL_STEPS = 1500


def space(method: str) -> SearchSpace:
    keys = {f"methods.{method}.{{task}}.{k}": k for k in ("latent_dim", "text_dim", "lr")}
    keys[f"methods.{method}.{{task}}.encoder_hidden"] = ("width", 256, 128)
    keys[f"methods.{method}.{{task}}.decoder_hidden"] = (128, 256, "width")
    keys.update({f"methods.{method}.{{task}}.{k}": k for k in OWN[method]})
    return SearchSpace(params={**COMMON, **OWN[method]}, keys=keys)


for _method in ("tcvae", "mmp"):
    for _task in ("toy2d", "pouring", "waving"):
        register_study(StudyDefinition(name=f"{_method}-{_task}", task=_task, method=_method,
                                       space=space(_method).for_task(_task),
                                       budget={f"methods.{_method}.{_task}.steps": TRIAL_STEPS}, n_trials=30,
                                       prune_monitor="val/recon"))  # val/loss weighs in beta / the latent terms
