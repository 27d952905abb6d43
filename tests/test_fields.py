"""Fields fit known signals; hypernetworks generate per-instance weights; deformations start at zero."""

import math

import pytest
import torch

from nfmp.config import FieldConfig, HyperConfig
from nfmp.fields import DeformedTemplateField, FourierEncoding, HyperNetwork, MLPShape, SharedMLP, batched_mlp


@pytest.mark.parametrize("form", ["fused", "per-tensor"])
def test_hypernetwork_shapes_and_batched_mlp_matches_a_loop(form):
    torch.manual_seed(0)
    target = MLPShape(in_dim=5, hidden_width=7, hidden_layers=2, out_dim=3)
    hyper = HyperNetwork(embedding_dim=4, target=target, hidden_width=8, hidden_layers=2, form=form)
    z = torch.randn(6, 4)
    params = hyper(z)
    assert [tuple(w.shape[1:]) for w, _ in params] == target.layer_sizes()
    assert all(w.shape[0] == 6 and b.shape == (6, w.shape[2]) for w, b in params)
    x = torch.randn(6, 11, 5)
    out = batched_mlp(x, params)
    for i in range(6):
        h = x[i]
        for k, (w, b) in enumerate(params):
            h = h @ w[i] + b[i]
            if k < len(params) - 1:
                h = torch.relu(h)
        torch.testing.assert_close(out[i], h, atol=1e-5, rtol=1e-5)
    assert not torch.allclose(out[0], out[1])  # different embeddings, different functions


@pytest.mark.parametrize("form", ["fused", "per-tensor"])
def test_deformation_is_exactly_zero_at_init_for_any_embedding(form):
    torch.manual_seed(0)
    field = DeformedTemplateField(2, 3, 8, FieldConfig(16, 2, 4), FieldConfig(16, 2, 2), HyperConfig(form, 16, 2))
    coords = torch.rand(5, 100, 2) - 0.5
    z = torch.randn(5, 8) * 3.0
    offsets = field.deformation(coords, z)
    assert torch.count_nonzero(offsets) == 0
    values, offsets = field(coords, z)
    assert torch.count_nonzero(offsets) == 0
    # ... but it can learn: the generating weights of the last layer receive gradient.
    values.sum().backward()
    last_rows = field.deformation_hyper.generators[-1].output.weight.grad
    assert last_rows.abs().sum() > 0


def _fit(model_fn, params, x, y, steps, lr=1e-2):
    optimizer = torch.optim.Adam(params, lr=lr)
    for _ in range(steps):
        loss = ((model_fn(x) - y) ** 2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    with torch.no_grad():
        return float(((model_fn(x) - y) ** 2).mean())


def test_field_fits_a_known_1d_signal_and_needs_the_encoding():
    torch.manual_seed(0)
    x = torch.linspace(-0.5, 0.5, 256).unsqueeze(-1)
    y = torch.sin(2 * math.pi * 3 * x) + 0.5 * torch.cos(2 * math.pi * 7 * x)
    errors = {}
    for bands in (0, 6):
        torch.manual_seed(0)
        encoding = FourierEncoding(1, bands)
        mlp = SharedMLP(MLPShape(encoding.out_dim, 64, 3, 1))
        errors[bands] = _fit(lambda v: mlp(encoding(v)), mlp.parameters(), x, y, steps=600)
    assert errors[6] < 1e-3, errors
    assert errors[0] > 20 * errors[6], errors  # without positional encoding the fit is far worse


def test_field_fits_a_known_2d_image():
    torch.manual_seed(0)
    side = 32
    grid = torch.stack(torch.meshgrid(torch.linspace(-0.5, 0.5, side), torch.linspace(-0.5, 0.5, side), indexing="ij"), -1).reshape(-1, 2)
    disc = ((grid**2).sum(-1, keepdim=True) < 0.09).float()
    target = torch.cat([disc, 0.5 * torch.sin(6 * grid[:, :1]) + 0.5, 1 - disc], dim=1) - 0.5
    encoding = FourierEncoding(2, 6)
    mlp = SharedMLP(MLPShape(encoding.out_dim, 64, 3, 3))
    mse = _fit(lambda v: mlp(encoding(v)), mlp.parameters(), grid, target, steps=800)
    psnr = 10 * math.log10(1.0 / mse)
    assert psnr > 28.0, psnr


def test_hypernetwork_fits_two_signals_from_two_embeddings():
    torch.manual_seed(0)
    encoding = FourierEncoding(1, 4)
    hyper = HyperNetwork(2, MLPShape(encoding.out_dim, 32, 2, 1), 32, 2, "fused")
    z = torch.nn.Parameter(torch.zeros(2, 2))
    t = torch.linspace(-0.5, 0.5, 100).reshape(1, 100, 1).expand(2, -1, -1)
    y = torch.stack([torch.sin(2 * math.pi * t[0]), t[0] ** 2])
    mse = _fit(lambda v: batched_mlp(encoding(v), hyper(z)), [*hyper.parameters(), z], t, y, steps=800, lr=3e-3)
    assert mse < 2e-3, mse
