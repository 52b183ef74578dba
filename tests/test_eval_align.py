"""Procrustes alignment (geometry/align.py): known similarity transforms are recovered exactly."""

from __future__ import annotations

import torch

from smartmocap.geometry.align import procrustes, procrustes_align
from smartmocap.geometry.rotations import random_rotation


def test_a_known_similarity_is_recovered():
    g = torch.Generator().manual_seed(0)
    pred = torch.randn(4, 22, 3, generator=g, dtype=torch.float64)
    R = random_rotation((4,), generator=g, dtype=torch.float64)
    s = torch.tensor([0.5, 1.0, 2.0, 1.3], dtype=torch.float64)
    t = torch.randn(4, 3, generator=g, dtype=torch.float64)
    target = s[:, None, None] * torch.einsum("bij,bnj->bni", R, pred) + t[:, None]
    s_e, R_e, t_e = procrustes(pred, target)
    assert torch.allclose(s_e, s) and torch.allclose(R_e, R, atol=1e-10) and torch.allclose(t_e, t)
    assert torch.allclose(procrustes_align(pred, target), target, atol=1e-10)


def test_reflections_are_not_used_and_scale_can_be_fixed():
    g = torch.Generator().manual_seed(1)
    pred = torch.randn(30, 3, generator=g, dtype=torch.float64)
    mirrored = pred * torch.tensor([-1.0, 1.0, 1.0], dtype=torch.float64)
    _, R, _ = procrustes(pred, mirrored)
    assert torch.linalg.det(R) > 0.999  # a rotation, not the reflection that would fit exactly
    s, R, _ = procrustes(pred, 2 * pred, scale=False)
    assert float(s) == 1.0 and torch.allclose(R, torch.eye(3, dtype=torch.float64), atol=1e-10)
    aligned = procrustes_align(pred, 2 * pred, scale=False)  # without scale: only the centroids meet
    assert torch.allclose(aligned, pred + pred.mean(0), atol=1e-10)
    assert torch.allclose(procrustes_align(pred, 2 * pred), 2 * pred, atol=1e-10)


def test_weights_select_the_points_that_count():
    g = torch.Generator().manual_seed(2)
    pred = torch.randn(10, 3, generator=g, dtype=torch.float64)
    target = pred + torch.tensor([1.0, 2.0, 3.0], dtype=torch.float64)
    target[7:] += 5.0  # three wrong points, weighted out
    w = torch.ones(10, dtype=torch.float64)
    w[7:] = 0.0
    assert torch.allclose(procrustes_align(pred, target, w)[:7], target[:7], atol=1e-10)
