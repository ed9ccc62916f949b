"""The objectives against hand-computed values and the properties the paper states."""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from bus.bev_grid import DEFAULT_GRID  # noqa: E402
from perception.training import dataset as ds  # noqa: E402
from perception.training import losses as L  # noqa: E402

R, A = DEFAULT_GRID.n_range, DEFAULT_GRID.n_azimuth
DR = DEFAULT_GRID.dr_m
DTH = math.radians(DEFAULT_GRID.hfov_deg) / A


def ray(*bins: int, mass: float = 1.0) -> torch.Tensor:
    p = torch.zeros(1, R, 1)
    for b in bins:
        p[0, b, 0] = mass
    return p


def test_emd_of_identical_rays_is_zero() -> None:
    p = torch.rand(2, R, A)
    assert float(L.radial(p, p.clone(), DR)) == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("k", [1, 2, 5, 17])
def test_shifting_mass_by_k_bins_costs_k_dr(k: int) -> None:
    assert float(L.radial(ray(3 + k), ray(3), DR)) == pytest.approx(k * DR, rel=1e-4)
    assert float(L.radial(ray(3), ray(3 + k), DR)) == pytest.approx(k * DR, rel=1e-4)


def test_radial_hand_computed() -> None:
    # CDFs (.5, 1, 1, 1, ...) vs (0, 0, .5, 1, ...): |diff| sums to .5 + 1 + .5 = 2 bins
    p, q = ray(0, 1, mass=0.5), ray(2, 3, mass=0.5)
    assert float(L.radial(p, q, 0.2)) == pytest.approx(0.4, rel=1e-4)


def test_radial_is_independent_of_total_mass() -> None:
    p, q = torch.rand(1, R, A), (torch.rand(1, R, A) > 0.8).float()
    assert float(L.radial(7.0 * p, q, DR)) == pytest.approx(float(L.radial(p, q, DR)), rel=1e-4)


def test_radial_averages_only_rays_with_structure() -> None:
    p, q = torch.zeros(1, R, 2), torch.zeros(1, R, 2)
    p[0, 5, 0], q[0, 2, 0] = 1.0, 1.0  # ray 0: 3 bins off
    p[0, 20, 1] = 1.0  # ray 1: prediction, but no true structure: not in Θ+
    assert float(L.radial(p, q, DR)) == pytest.approx(3 * DR, rel=1e-4)
    valid = torch.tensor([[False, True]])
    assert float(L.radial(p, q, DR, valid)) == 0.0


def sfp_of(fp_rc: tuple[int, int], d_max_cells: float = 10.0) -> float:
    y = np.zeros(DEFAULT_GRID.shape, np.float32)
    y[30, 30] = 1
    p = np.zeros_like(y)
    p[30, 30] = 0.9  # a true positive: never penalised
    p[fp_rc] = 0.5
    dist = ds.target_distance(y, 1e3)
    t = lambda a: torch.from_numpy(a)[None]  # noqa: E731
    return float(L.spatial_fp(t(p), t(y), t(dist), d_max_cells, DEFAULT_GRID.cell_m))


def test_sfp_hand_computed_and_grows_with_distance() -> None:
    assert sfp_of((30, 33)) == pytest.approx(0.3, rel=1e-3)  # 3 cells away, δ = 0.1 m
    values = [sfp_of((30, 30 + d)) for d in (1, 2, 4, 8)]
    assert values == sorted(values) and values[0] < values[-1]
    assert sfp_of((30, 45), d_max_cells=5) == pytest.approx(0.5, rel=1e-3)  # clipped at D_max


def test_sfp_is_normalised_by_false_positive_mass() -> None:
    a = sfp_of((30, 34))
    y = np.zeros(DEFAULT_GRID.shape, np.float32)
    y[30, 30] = 1
    p = np.zeros_like(y)
    p[30, 34] = 0.05  # a tenth of the mass at the same distance: same loss
    t = lambda x: torch.from_numpy(x)[None]  # noqa: E731
    b = float(L.spatial_fp(t(p), t(y), t(ds.target_distance(y, 1e3)), 10, DEFAULT_GRID.cell_m))
    assert b == pytest.approx(a, rel=1e-3)


def test_target_transport_units_and_mass_independence() -> None:
    q = torch.zeros(1, R, A)
    q[0, 10, 20] = 1
    p_r = torch.zeros(1, R, A)
    p_r[0, 13, 20] = 1  # 3 range bins off
    p_a = torch.zeros(1, R, A)
    p_a[0, 10, 22] = 1  # 2 rays off: 2 Δθ at 5 m
    assert float(L.target_transport(p_r, q, DR, DTH)) == pytest.approx(3 * DR, rel=1e-4)
    assert float(L.target_transport(p_a, q, DR, DTH)) == pytest.approx(2 * DTH * 5.0, rel=1e-4)
    # mass 0.01: only the ε of the normalisation (1e-6) is felt, summed over the far CDF tail
    assert float(L.target_transport(0.01 * p_a, q, DR, DTH)) == pytest.approx(2 * DTH * 5.0, rel=5e-3)
    assert float(L.target_transport(q.clone(), q, DR, DTH)) == pytest.approx(0.0, abs=1e-6)


def test_distillation_weight_grows_with_range() -> None:
    r = torch.from_numpy(DEFAULT_GRID.range_centers_m.astype(np.float32))
    w = L.distill_weights(r)
    assert torch.all(w[1:] > w[:-1])
    assert float(w[0]) == pytest.approx(1 + DEFAULT_GRID.range_centers_m[0] / 5)
    near, far, zt = torch.zeros(1, R, A), torch.zeros(1, R, A), torch.zeros(1, R, A)
    near[0, 0, 0], far[0, R - 1, 0] = 1.0, 1.0
    assert float(L.distill(far, zt, r)) > float(L.distill(near, zt, r))
    assert float(L.distill(far, zt, r)) == pytest.approx(float(w[-1]) / (R * A), rel=1e-5)


def test_anchor_and_masked_task_loss() -> None:
    z = torch.randn(2, 8, 8)
    assert float(L.anchor(z, z.clone())) == 0.0
    assert float(L.anchor(z + 2.0, z)) == pytest.approx(4.0, rel=1e-5)
    y, m = torch.zeros(1, 4), torch.tensor([[1.0, 1.0, 0.0, 0.0]])
    good = torch.tensor([[-9.0, -9.0, 9.0, 9.0]])  # wrong only where masked out
    assert float(L.masked_bce(good, y, m)) < 1e-3
    assert float(L.masked_bce(-good, y, m)) > 5


def test_the_unlabelled_anchor_holds_occupancy_and_target_everywhere_and_structure_where_unobserved() -> None:
    """anchor_heads = "unlabelled" (fine-tuning on sonar labels): channel 0 (occupancy) and 2 (target) against the
    frozen logits over every cell, channel 1 (structure) only where the set observed nothing; observability (3)
    is not held (the set labels it)."""
    frozen = torch.randn(2, 4, 8, 8)
    observed = torch.zeros(2, 8, 8)
    observed[:, :4] = 1.0  # the near half observed
    assert float(L.anchor_unlabelled(frozen.clone(), frozen, observed)) == 0.0
    for ch, shift, want in ((0, 2.0, 4.0), (2, 2.0, 4.0), (3, 2.0, 0.0)):
        moved = frozen.clone()
        moved[:, ch] += shift
        assert float(L.anchor_unlabelled(moved, frozen, observed)) == pytest.approx(want, abs=1e-5), ch
    moved = frozen.clone()
    moved[:, 1, :4] += 2.0  # structure moved where observed: the labels say what it is there, not the anchor
    assert float(L.anchor_unlabelled(moved, frozen, observed)) == pytest.approx(0.0, abs=1e-6)
    moved[:, 1, 4:] += 2.0  # and where unobserved: held, over the half of the cells it covers
    assert float(L.anchor_unlabelled(moved, frozen, observed)) == pytest.approx(2.0, rel=1e-5)


def test_range_ce_ignores_unobserved_rays() -> None:
    logits = torch.zeros(1, R + 1, 2)
    logits[0, 4, 0] = 20.0
    hit = torch.tensor([[4, 9]])
    assert float(L.range_ce(logits, hit, torch.tensor([[True, False]]))) < 1e-6
    assert float(L.range_ce(logits, hit, torch.tensor([[True, True]]))) > 1.0
