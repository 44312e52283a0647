"""Discrepancies between the features of a source and a target batch, the losses of the
feature-alignment methods of `diagnosis.transfer`.

- `coral_loss`: the Deep CORAL loss (Sun & Saenko, "Deep CORAL: Correlation Alignment for Deep
  Domain Adaptation", ECCV 2016 workshops);
- `multi_kernel_mmd`: a multi-kernel Gaussian MMD (Long, Cao, Wang & Jordan, "Learning
  Transferable Features with Deep Adaptation Networks", ICML 2015);
- `DomainAdversary`: a domain classifier behind a gradient reversal layer, its coefficient
  ramped by `dann_coefficient` over the training (Ganin et al., "Domain-Adversarial Training of
  Neural Networks", JMLR 17(59), 2016).

Each is also an `nn.Module` discrepancy called as ``discrepancy(source, target, progress)``
(features [Ns, d] and [Nt, d], progress: the share of the training done) -> loss, as
`diagnosis.adaptation.AlignmentObjective` adds it to the cross-entropy.
"""

from __future__ import annotations

import math

import torch
from torch import nn

MMD_BANDWIDTHS = (0.25, 0.5, 1.0, 2.0, 4.0)
"""Gaussian kernel bandwidths of `multi_kernel_mmd`, in units of the batch's mean squared
pairwise feature distance."""
DOMAIN_HIDDEN = 100
"""Hidden units of DANN's domain classifier."""


def coral_loss(source: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Deep CORAL loss (Sun & Saenko 2016, eq. 1) of features [Ns, d] and [Nt, d]:
    ||C_s - C_t||_F^2 / (4 d^2), C the unbiased feature covariances (N >= 2 each)."""
    d = source.shape[1]
    return (torch.cov(source.T) - torch.cov(target.T)).pow(2).sum() / (4 * d * d)


def multi_kernel_mmd(
    source: torch.Tensor, target: torch.Tensor, bandwidths=MMD_BANDWIDTHS
) -> torch.Tensor:
    """Squared MMD (biased estimate) of features [Ns, d] and [Nt, d] under the equally
    weighted sum of Gaussian kernels exp(-||a - b||^2 / (m s)), m in `bandwidths` and s the mean
    squared distance between distinct points of both batches (not back-propagated). Long et al.
    2015 use such a family of 2^k-spaced bandwidths (their kernel weights are learnt; here
    fixed and equal)."""
    joint = torch.cat([source, target])
    squared = joint.pow(2).sum(1)
    distances = (squared[:, None] + squared[None, :] - 2 * joint @ joint.T).clamp_min(0)
    n = len(joint)
    scale = (distances.detach().sum() / (n * n - n)).clamp_min(1e-12)
    kernel = sum(torch.exp(-distances / (m * scale)) for m in bandwidths)
    ns = len(source)
    return kernel[:ns, :ns].mean() + kernel[ns:, ns:].mean() - 2 * kernel[:ns, ns:].mean()


class _ReverseGradient(torch.autograd.Function):
    """Identity forward, gradient times -coefficient backward (Ganin et al. 2016)."""

    @staticmethod
    def forward(ctx, x, coefficient):
        ctx.coefficient = coefficient
        return x.view_as(x)

    @staticmethod
    def backward(ctx, grad):
        return -ctx.coefficient * grad, None


def dann_coefficient(progress: float) -> float:
    """Gradient reversal coefficient 2 / (1 + exp(-10 p)) - 1 at training progress p in [0, 1]
    (Ganin et al. 2016, section 5.2.2): 0 at the start, towards 1 at the end."""
    return 2 / (1 + math.exp(-10 * progress)) - 1


class CoralDiscrepancy(nn.Module):
    """`coral_loss` as a discrepancy (source, target, progress) -> loss."""

    def forward(self, source, target, progress):
        return coral_loss(source, target)


class MMDDiscrepancy(nn.Module):
    """`multi_kernel_mmd` as a discrepancy (source, target, progress) -> loss."""

    def forward(self, source, target, progress):
        return multi_kernel_mmd(source, target)


class DomainAdversary(nn.Module):
    """DANN's domain classifier (feature_dim -> DOMAIN_HIDDEN -> ReLU -> 1 logit) behind a
    gradient reversal layer: its binary cross-entropy (source 0, target 1) trains it to tell
    the domains apart and, reversed, the features to confuse it."""

    def __init__(self, feature_dim: int):
        super().__init__()
        self.classifier = nn.Sequential(
            nn.Linear(feature_dim, DOMAIN_HIDDEN), nn.ReLU(), nn.Linear(DOMAIN_HIDDEN, 1)
        )

    def forward(self, source, target, progress):
        features = _ReverseGradient.apply(torch.cat([source, target]), dann_coefficient(progress))
        domain = torch.cat([torch.zeros(len(source)), torch.ones(len(target))]).to(source.device)
        logits = self.classifier(features).squeeze(1)
        return nn.functional.binary_cross_entropy_with_logits(logits, domain)
