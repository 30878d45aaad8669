"""The attention window: patches, masks, gradients, size-agnostic covariance network, likelihood fit."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from hide.planners.window import AttentionWindow, WindowParams, crop_patches


def test_crop_patches_are_centred_and_padded_with_walls():
    maps = torch.arange(2 * 6 * 7, dtype=torch.float32).view(1, 2, 6, 7) + 1
    patch = crop_patches(maps, torch.tensor([[0.2, 6.9]]), 5)
    assert patch.shape == (1, 2, 5, 5)
    assert patch[0, 0, 2, 2] == maps[0, 0, 0, 6]
    assert patch[0, 1, 3, 1] == maps[0, 1, 1, 5]  # patch (3, 1) ↔ pixel (0 - 2 + 3, 6 - 2 + 1)
    assert (patch[0, :, :2, :] == 0).all() and (patch[0, :, :, 3:] == 0).all()  # outside: 0 = wall


def test_learned_mask_is_differentiable_and_peaks_at_the_agent():
    win = AttentionWindow("learned", shape="gaussian")
    sr = torch.tensor([2.0], requires_grad=True)
    sc = torch.tensor([1.0], requires_grad=True)
    rho = torch.tensor([0.3], requires_grad=True)
    params = WindowParams(sr, sc, rho)
    pos = torch.tensor([[5.5, 6.5]])
    m = win.mask(params, pos, 12, 13)
    assert float(m[0, 5, 6].detach()) == pytest.approx(1.0)
    assert m[0, 0, 0] < m[0, 5, 6]
    # mask_at agrees with the full map
    pix = torch.tensor([[7, 7]])
    assert float(win.mask_at(params, pos, pix)[0].detach()) == pytest.approx(float(m[0, 7, 7].detach()))
    m.sum().backward()
    assert all(t.grad is not None and t.grad.abs().item() > 0 for t in (sr, sc, rho))


def test_ellipse_mask_is_flat_inside_and_zero_beyond_truncation():
    win = AttentionWindow("learned", shape="ellipse", radius=2.0, temperature=0.1, truncate=3.0)
    params = WindowParams(torch.tensor([2.0]), torch.tensor([2.0]), torch.tensor([0.0]))
    m = win.mask(params, torch.tensor([[10.5, 10.5]]), 21, 21)[0]
    assert m[10, 10] > 0.999 and m[10, 11] > 0.999        # inside the 2σ ellipse
    assert m[10, 10 + 5] < 0.01                            # 2.5σ away
    assert (m[10, 17:] == 0).all()                         # beyond 3σ
    # wider σ along rows than columns → the mask extends further along rows
    params = WindowParams(torch.tensor([3.0]), torch.tensor([1.0]), torch.tensor([0.0]))
    m = win.mask(params, torch.tensor([[10.5, 10.5]]), 21, 21)[0]
    assert m[14, 10] > 0.5 > m[10, 14]


@pytest.mark.parametrize("kind, ones", [("fixed3", 9), ("fixed5", 25), ("fixed9", 81)])
def test_fixed_windows_are_hard_pixel_squares(kind, ones):
    win = AttentionWindow(kind)
    m = win.mask(None, torch.tensor([[10.3, 10.9]]), 24, 24)
    assert set(m.unique().tolist()) == {0.0, 1.0}
    assert int(m.sum()) == ones
    assert m[0, 10, 10] == 1
    half = int(kind[-1]) // 2
    assert win.mask_at(None, torch.tensor([[10.3, 10.9]]), torch.tensor([[10 + half, 10 - half]]))[0] == 1
    assert win.mask_at(None, torch.tensor([[10.3, 10.9]]), torch.tensor([[10 + half + 1, 10]]))[0] == 0


def test_none_window_passes_everything():
    win = AttentionWindow("none")
    assert (win.mask(None, torch.tensor([[1.0, 1.0]]), 5, 8) == 1).all()


@pytest.mark.parametrize("shape", [(24, 24), (32, 32), (20, 36), (9, 9)])
def test_covariance_network_runs_on_any_grid_shape(shape):
    torch.manual_seed(0)
    win = AttentionWindow("learned")
    h, w = shape
    grid = torch.ones(2, h, w)
    value = -torch.rand(2, h, w)
    params = win.params(value, grid, torch.tensor([[1.5, 1.5], [h - 0.5, w - 0.5]]))
    cov = params.covariance()
    assert cov.shape == (2, 2, 2)
    assert (torch.linalg.eigvalsh(cov) > 0).all()
    assert (params.sigma_row >= win.sigma_min).all() and (params.sigma_row <= win.sigma_max).all()


def test_sigma_depends_on_local_structure():
    torch.manual_seed(0)
    win = AttentionWindow("learned")
    corridor = torch.zeros(1, 24, 24)
    corridor[0, 11:13, :] = 1.0
    room = torch.ones(1, 24, 24)
    pos = torch.tensor([[12.0, 12.0]])
    a = win.params(torch.zeros(1, 24, 24) - 0.5, corridor, pos)
    b = win.params(torch.zeros(1, 24, 24) - 0.5, room, pos)
    assert not torch.allclose(a.covariance(), b.covariance())


def test_likelihood_fit_recovers_the_displacement_covariance():
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    win = AttentionWindow("learned")
    opt = torch.optim.Adam(win.parameters(), lr=0.01)
    true = np.array([[4.0, 1.2], [1.2, 1.0]])
    disp = torch.from_numpy(rng.multivariate_normal([0, 0], true, size=256)).float()
    grid = torch.ones(256, 16, 16)
    value = torch.zeros(256, 16, 16) - 0.5
    pos = torch.full((256, 2), 8.5)
    for _ in range(150):
        nll = win.params(value, grid, pos).nll(disp).mean()
        opt.zero_grad()
        nll.backward()
        opt.step()
    cov = win.params(value[:1], grid[:1], pos[:1]).covariance()[0].detach().numpy()
    emp = np.cov(disp.numpy().T)
    np.testing.assert_allclose(cov, emp, atol=0.15)


def test_window_nll_is_the_bivariate_gaussian() -> None:
    g = torch.Generator().manual_seed(0)
    sr, sc = 0.5 + 5 * torch.rand(64, generator=g), 0.5 + 5 * torch.rand(64, generator=g)
    rho = 1.8 * torch.rand(64, generator=g) - 0.9
    d = 6 * torch.randn(64, 2, generator=g)
    cov = torch.stack([torch.stack([sr * sr, rho * sr * sc], -1), torch.stack([rho * sr * sc, sc * sc], -1)], -2)
    exact = -torch.distributions.MultivariateNormal(torch.zeros(2), covariance_matrix=cov).log_prob(d)
    torch.testing.assert_close(WindowParams(sr, sc, rho).nll(d), exact, atol=1e-4, rtol=1e-4)


def test_bad_window_options_raise():
    with pytest.raises(ValueError, match="fixed7"):
        AttentionWindow("fixed7")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="odd"):
        AttentionWindow("learned", patch=14)
