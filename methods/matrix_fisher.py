"""The matrix Fisher distribution on SO(3), in torch: p(R | A) = exp(tr(Aᵀ R)) / c(A),
a density with respect to the uniform (Haar) probability on SO(3), for any 3×3 A.

With A = U S Vᵀ (the "proper" SVD: U and V carry one common determinant, s1 ≥ s2 ≥ |s3|
and s3 takes the sign of det A), c(A) = c(S), and Mohlin, Sullivan & Bianchi (NeurIPS
2020, eq. 7) write it as a one-dimensional integral of Bessel functions:

    c(S) = ∫_{-1}^{1} ½ I0(½(s1 − s2)(1 − u)) I0(½(s1 + s2)(1 + u)) exp(s3 u) du.

Here that integral is taken by Gauss-Legendre quadrature after two exact rewrites that
keep it finite in any precision: the largest exponent, s1 + s2 + s3, is taken out (I0
becomes torch's scaled i0e), and the variable is changed so that the factor
exp(−(s2 + s3)(1 − u)), which concentrates at u = 1 as A grows, becomes flat. This file
is hand-written because no maintained library (roma included) has the normaliser;
tests/test_matrix_fisher.py checks it against numerical integration over SO(3).

The gradient of log c(A) is the mean E[R] = U diag(∂ log c / ∂s) Vᵀ (an exponential
family's identity), which ``log_normaliser`` uses as its backward: differentiating
through the SVD instead would divide by s_i² − s_j², which an untrained network's nearly
zero A makes infinite.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import roma
import torch

QUADRATURE_NODES = 128
_NODES, _WEIGHTS = np.polynomial.legendre.leggauss(QUADRATURE_NODES)


def log_normaliser_of_signed(s: torch.Tensor) -> torch.Tensor:
    """log c(S) for proper singular values s (..., 3), s1 ≥ s2 ≥ |s3|; differentiable."""
    s1, s2, s3 = s.unbind(-1)
    a, b = (s1 - s2) / 2, (s1 + s2) / 2
    k = (s2 + s3).clamp_min(1e-12)[..., None]  # ≥ 0 for proper singular values
    # t = 1 - u in [0, 2]; with w = (1 - exp(-k t)) / k the weight exp(-k t) dt is dw.
    span = -torch.expm1(-2 * k) / k
    nodes = torch.as_tensor(_NODES, dtype=s.dtype, device=s.device)
    weights = torch.as_tensor(_WEIGHTS, dtype=s.dtype, device=s.device)
    w = (nodes + 1) / 2 * span
    t = (-torch.log1p(-k * w) / k).clamp(0, 2)
    bessels = torch.special.i0e(a[..., None] * t) * torch.special.i0e(b[..., None] * (2 - t))
    integral = (weights * bessels).sum(-1) * span[..., 0] / 4  # ½ of the integrand, ½ of dw
    return s1 + s2 + s3 + torch.log(integral)


def proper_svd(A: torch.Tensor):
    """U, s, Vᵀ with U S Vᵀ = A, det U = det V and s3 signed, in float64."""
    U, s, Vh = torch.linalg.svd(A.detach().double())
    sign = torch.linalg.det(U @ Vh)
    s = torch.cat([s[..., :2], s[..., 2:] * sign[..., None]], -1)
    U = torch.cat([U[..., :2], U[..., 2:] * sign[..., None, None]], -1)
    return U, s, Vh


class _LogNormaliser(torch.autograd.Function):
    @staticmethod
    def forward(ctx, A):
        U, s, Vh = proper_svd(A)
        with torch.enable_grad():
            s = s.requires_grad_()
            log_c = log_normaliser_of_signed(s)
            (slope,) = torch.autograd.grad(log_c.sum(), s)
        ctx.save_for_backward((U * slope[..., None, :]) @ Vh)
        return log_c.detach().to(A.dtype)

    @staticmethod
    def backward(ctx, grad):
        (mean,) = ctx.saved_tensors
        return grad[..., None, None] * mean.to(grad.dtype)


def log_normaliser(A: torch.Tensor) -> torch.Tensor:
    """log c(A) for A (..., 3, 3), with E[R] as its gradient."""
    return _LogNormaliser.apply(A)


@dataclass(frozen=True)
class Summary:
    """What one forward pass's A gives, without gradients: the mode (the most likely
    rotation), the mean E[R] (not a rotation) and the entropy in nats relative to the
    uniform distribution (0 for A = 0, more negative the more concentrated)."""

    mode: torch.Tensor
    mean: torch.Tensor
    entropy: torch.Tensor


@torch.no_grad()
def summarise(A: torch.Tensor) -> Summary:
    U, s, Vh = proper_svd(A)
    with torch.enable_grad():
        s = s.requires_grad_()
        log_c = log_normaliser_of_signed(s)
        (slope,) = torch.autograd.grad(log_c.sum(), s)
    entropy = log_c.detach() - (s.detach() * slope).sum(-1)  # log c − tr(Aᵀ E[R])
    mode = roma.special_procrustes(A.detach().double())
    mean = (U * slope[..., None, :]) @ Vh
    return Summary(mode.to(A.dtype), mean.to(A.dtype), entropy.to(A.dtype))


def negative_log_likelihood(A: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
    """−log p(R | A) for rotations R (..., 3, 3)."""
    return log_normaliser(A) - (A * R).sum((-2, -1))


def cross_entropy(target_mean: torch.Tensor, A: torch.Tensor) -> torch.Tensor:
    """−E_q[log p(R | A)] where q has mean ``target_mean`` (Summary.mean of q's A): the
    loss between two matrix Fisher distributions that FisherMatch trains the student with
    (it takes it through the equivalent Bingham distributions; here it is exact)."""
    return log_normaliser(A) - (A * target_mean).sum((-2, -1))
