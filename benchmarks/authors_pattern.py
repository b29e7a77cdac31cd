"""The sampling pattern of the MMFP authors' public code, re-implemented on our trained model, for timing.

Re-implemented from reading Gabe-YHLee/MMLfD-Tutorial (``models/lfm.py``: ``FlowMatching.sample`` / ``velocity`` /
``forward``; ``utils/utils.py``: ``conditional_ode_integrator``; ``8. mmfp.ipynb``: how it is called), not copied.
What that code does for ``sample([text] * n, dt=0.1, guidance=g)``:

* the condition is the list of n copies of the text, and **every velocity evaluation re-encodes it**:
  ``SentenceTransformer.encode`` on the n strings, then the text network on the n vectors;
* with guidance (their evaluation passes ``guidance=1``, the notebook 1.5) each evaluation computes the velocity
  twice, for the n texts and for n copies of a "core text" true of every motion, and mixes
  ``v0 + g (vc - v0)``;
* fixed-step Euler from t = 0 to 1 with dt = 0.1 (10 steps), a (n, 1) time tensor advanced each step, a deep copy
  of the state kept per step;
* de-normalise the latent and decode it.

Here the networks are ours (text network h, velocity net v, decoder of a trained MMFP), the encoder is the one
our model was trained with (their ``bert-base-nli-mean-tokens`` is not installable offline), and the ODE starts at
our path's sigma_0 z0 as our model was trained to. With ``guidance=1`` the mix equals the conditional velocity, so
the samples equal our model's Euler 10-step samples (checked by ``latency.py``): the comparison is of the pattern,
on the same checkpoint.
"""

from __future__ import annotations

import copy

import torch

CORE_TEXT = "give me a drink, anything please."  # their default "core text"


def authors_sample(model, text: str, n: int, generator: torch.Generator | None = None, dt: float = 0.1,
                   guidance: float | None = 1.0) -> torch.Tensor:
    """n trajectories (n, T, *Q) for ``text`` from an MMFP ``model``, sampled the way the authors' code does."""
    st = model._text_encoder.model  # the SentenceTransformer
    flow = model.flow
    texts = [text] * n

    def conditional_velocity(t: torch.Tensor, z: torch.Tensor, batch_texts: list[str]) -> torch.Tensor:
        query = torch.tensor(st.encode(batch_texts), dtype=torch.float32)  # every evaluation re-encodes
        tau = model.condition(flow.h(query))
        return flow.v(z, tau, t)

    def velocity(t: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        if guidance is None:
            return conditional_velocity(t, z, texts)
        v0 = conditional_velocity(t, z, [CORE_TEXT] * n)
        vc = conditional_velocity(t, z, texts)
        return v0 + guidance * (vc - v0)

    with torch.no_grad():
        z = flow.path.sigma0 * torch.randn(n, model.z_mean.shape[0], generator=generator)
        t = torch.zeros(n, 1)
        path = [copy.deepcopy(z.unsqueeze(1))]
        for _ in range(int(round(1.0 / dt))):
            z = z + copy.copy(velocity(t, z).detach()) * dt
            t = t + torch.tensor(dt, dtype=torch.float32)
            path.append(copy.deepcopy(z.unsqueeze(1)))
        z = z * model.z_std + model.z_mean
        return model.manifold.decode(z)
