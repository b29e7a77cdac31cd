"""The motion manifold's low-pass decoder (``manifold.decoder_basis: dct``): the DCT basis, the layer's layout, that
every decoded trajectory lies in the span of the K slowest cosines (no step-to-step jitter whatever the code), the
cap at the horizon, config errors, and a checkpoint round trip."""

from __future__ import annotations

import pytest
import torch

from mmfp.core.geometry import mean_squared_jerk
from mmfp.core.nets import TemporalBasis, dct_basis
from mmfp.errors import MMFPError
from mmfp.methods.base import TaskSpec
from mmfp.methods.checkpoint import load_checkpoint
from mmfp.methods.manifold import ManifoldConfig, MotionManifold


def test_dct_basis_is_orthonormal_and_ordered_by_frequency():
    B = dct_basis(50, 12).double()
    assert B.shape == (50, 12)
    assert torch.allclose(B.T @ B, torch.eye(12, dtype=torch.float64), atol=1e-6)
    assert torch.allclose(B[:, 0], B[0, 0].expand(50))  # the mean
    sign_changes = [(torch.diff(torch.sign(B[:, k])) != 0).sum().item() for k in range(12)]
    assert sign_changes == list(range(12))  # column k crosses zero k times
    with pytest.raises(ValueError, match="1 to 50 vectors"):
        dct_basis(50, 51)


def test_temporal_basis_layout_matches_explicit_sum():
    layer = TemporalBasis(T=20, K=5, channels=3)
    c = torch.randn(4, 5 * 3)
    v = layer(c)
    assert v.shape == (4, 20 * 3)
    explicit = torch.einsum("tk,nkj->ntj", dct_basis(20, 5), c.reshape(4, 5, 3)).reshape(4, 60)
    assert torch.allclose(v, explicit, atol=1e-6)
    assert "basis" not in layer.state_dict()  # rebuilt from (T, K), never stored


def manifold(space: str, T: int, basis: str, n_basis: int = 8) -> MotionManifold:
    cfg = ManifoldConfig(latent_dim=3, encoder_hidden=(16,), decoder_hidden=(16,), n_mixup=8,
                         decoder_basis=basis, n_basis=n_basis)
    q_shape = (4, 4) if space == "SE3" else (2,)
    torch.manual_seed(0)
    return MotionManifold(cfg, TaskSpec("t", space, T, q_shape, 0))


@pytest.mark.parametrize("space", ["R2", "SE3"])
def test_decoded_trajectories_lie_in_the_low_pass_span(space):
    m = manifold(space, T=60, basis="dct", n_basis=8)
    with torch.no_grad():
        for layer in m.decoder.modules():  # large random weights: a rough decoder if it could be rough
            if isinstance(layer, torch.nn.Linear):
                layer.weight.mul_(5.0)
        z = 3.0 * torch.randn(16, 3)
        # the decoder's flat coordinates (for SE(3), rotation vectors and positions about the reference poses)
        flat = m.decoder(z).reshape(16, 60, -1).double()
    B = dct_basis(60, 8).double()
    projected = torch.einsum("tk,sk,nsj->ntj", B, B, flat)
    assert torch.allclose(projected, flat, atol=1e-4 * flat.abs().max().item())
    rough = manifold(space, T=60, basis="none")
    with torch.no_grad():
        for layer in rough.decoder.modules():
            if isinstance(layer, torch.nn.Linear):
                layer.weight.mul_(5.0)
        x_rough = rough.decode(z)
    smooth_jerk = mean_squared_jerk(m.decode(z).detach().double(), space).mean()
    rough_jerk = mean_squared_jerk(x_rough.double(), space).mean()
    assert smooth_jerk < 0.01 * rough_jerk


def test_n_basis_is_capped_at_the_horizon():
    m = manifold("R2", T=10, basis="dct", n_basis=64)
    layer = m.decoder[-1]
    assert isinstance(layer, TemporalBasis) and layer.K == 10
    assert m.decode(torch.randn(2, 3)).shape == (2, 10, 2)


@pytest.mark.parametrize("field, value, match", [
    ("decoder_basis", "bspline", "manifold.decoder_basis must be 'none' or 'dct'"),
    ("n_basis", 0, "manifold.n_basis must be >= 1"),
])
def test_bad_basis_settings_name_the_key(field, value, match):
    with pytest.raises(MMFPError, match=match):
        ManifoldConfig(**{field: value})


def test_checkpoint_round_trip_keeps_the_basis(tmp_path):
    m = manifold("R2", T=30, basis="dct", n_basis=6)
    m.coords.fit(torch.randn(5, 30, 2))
    path = m.save(tmp_path / "manifold.pt")
    again = load_checkpoint(path)
    assert isinstance(again, MotionManifold) and again.config.decoder_basis == "dct"
    z = torch.randn(4, 3)
    with torch.no_grad():
        assert torch.equal(again.decode(z), m.decode(z))
