"""The matrix Fisher normaliser and its by-products against integration over SO(3)."""

import numpy as np
import pytest
import roma
import torch
from scipy.spatial.transform import Rotation

from methods import matrix_fisher as mf


def haar_grid(n: int = 48):
    """Rotations and weights of a product rule over ZYZ Euler angles for the uniform
    probability on SO(3): Gauss-Legendre in cos β (the Haar density's sin β), the periodic
    trapezoid rule (exact for trigonometric polynomials) in the two other angles."""
    x, wx = np.polynomial.legendre.leggauss(n)
    angle = np.arange(2 * n) * np.pi / n
    alpha, beta, gamma = np.meshgrid(angle, np.arccos(x), angle, indexing="ij")
    weight = np.broadcast_to(wx[None, :, None], alpha.shape) / 2 / (2 * n) ** 2
    eulers = np.stack([alpha, beta, gamma], -1).reshape(-1, 3)
    return Rotation.from_euler("ZYZ", eulers).as_matrix(), weight.reshape(-1)


@pytest.fixture(scope="module")
def grid():
    return haar_grid()


A_CASES = [np.zeros((3, 3)), np.diag([1.0, 0.5, 0.2]), np.diag([4.0, 3.0, -1.0]),
           np.diag([6.0, 1.0, 0.5]), np.diag([-3.0, -2.0, -1.0])]


@pytest.mark.parametrize("A", A_CASES + [np.random.default_rng(0).normal(0, 2, (3, 3))])
def test_log_normaliser_matches_integration_over_so3(A, grid):
    rotations, weights = grid
    exponents = np.einsum("ij,nij->n", A, rotations)
    top = exponents.max()
    expected = top + np.log(np.sum(weights * np.exp(exponents - top)))
    got = mf.log_normaliser(torch.tensor(A)).item()
    assert got == pytest.approx(expected, abs=1e-6)
    assert mf.log_normaliser(torch.zeros(3, 3)).item() == pytest.approx(0.0, abs=1e-9)


def test_mean_and_entropy_match_integration_and_the_mode_is_the_densest_rotation(grid):
    rotations, weights = grid
    A = roma.random_rotmat(generator=torch.Generator().manual_seed(1)).double() @ torch.diag(
        torch.tensor([5.0, 2.0, 1.0], dtype=torch.float64))
    density = weights * np.exp(np.einsum("ij,nij->n", A.numpy(), rotations)
                               - mf.log_normaliser(A).item())
    assert density.sum() == pytest.approx(1.0, abs=1e-8)
    summary = mf.summarise(A)
    np.testing.assert_allclose(summary.mean.numpy(), np.einsum("n,nij->ij", density, rotations),
                               atol=1e-6)
    entropy = -np.sum(density * np.log(density / weights))
    assert summary.entropy.item() == pytest.approx(entropy, abs=1e-6)
    assert torch.allclose(summary.mode @ summary.mode.T, torch.eye(3, dtype=A.dtype))
    densest = rotations[np.argmax(density / weights)]
    assert np.degrees(np.arccos((np.trace(summary.mode.numpy().T @ densest) - 1) / 2)) < 5


def test_the_gradient_of_the_log_normaliser_is_the_mean():
    A = torch.tensor([[2.0, 0.3, -0.5], [0.1, -1.0, 0.4], [0.7, 0.2, 1.5]], dtype=torch.float64,
                     requires_grad=True)
    assert torch.autograd.gradcheck(mf.log_normaliser, (A,))
    mf.log_normaliser(A).backward()
    torch.testing.assert_close(A.grad, mf.summarise(A).mean)


def test_an_untrained_networks_output_gives_finite_losses_and_gradients_in_float32():
    A = torch.zeros(8, 3, 3)
    A[1:] = torch.randn(7, 3, 3) * torch.tensor([1e-6, 1e-2, 1, 50, 300, 1e3, 1e4])[:, None, None]
    A.requires_grad_()
    R = roma.random_rotmat(8, generator=torch.Generator().manual_seed(0))
    summary = mf.summarise(A)
    loss = mf.negative_log_likelihood(A, R) + mf.cross_entropy(summary.mean, A)
    loss.sum().backward()
    assert torch.isfinite(loss).all() and torch.isfinite(A.grad).all()
    assert torch.isfinite(summary.entropy).all() and (summary.entropy <= 1e-6).all()
    # the nearer A is to zero, the nearer the distribution is to uniform
    assert summary.entropy[0].item() == pytest.approx(0.0, abs=1e-6)
    # the cross-entropy of a distribution with itself is its entropy, its minimum
    assert mf.cross_entropy(summary.mean, A.detach())[4].item() == pytest.approx(
        summary.entropy[4].item(), rel=1e-4)


def test_a_concentrated_normaliser_approaches_laplaces_approximation():
    s = np.array([2000.0, 1500.0, 1000.0])  # far too peaked for the grid
    laplace = s.sum() - 0.5 * np.log(8 * np.pi * (s[0] + s[1]) * (s[0] + s[2]) * (s[1] + s[2]))
    assert mf.log_normaliser(torch.tensor(np.diag(s))).item() == pytest.approx(laplace, abs=1e-3)
