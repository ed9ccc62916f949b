"""Shapes of the network and the grid geometry it shares with bus/bev_grid.py."""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from bus.bev_grid import DEFAULT_GRID, BevGrid  # noqa: E402
from perception.training.model import (  # noqa: E402
    FIELDS,
    OUTSIDE_LOGIT,
    AquaBevNet,
    CausalRange,
    ModelConfig,
    PolarQueries,
)

TINY = ModelConfig(input_w=64, input_h=40, width=16, encoder=[8, 16], heads=2, causal_layers=1)


def test_output_shapes_follow_the_grid() -> None:
    net = AquaBevNet(TINY).eval()
    out = net(torch.randn(2, 3, 40, 64))
    g = DEFAULT_GRID
    assert out["polar"].shape == (2, len(FIELDS), g.n_range, g.n_azimuth)
    assert out["bev"].shape == (2, len(FIELDS), g.rows, g.cols)
    assert out["range_logits"].shape == (2, g.n_range + 1, g.n_azimuth)
    small = BevGrid(x_max_m=3.2, y_half_m=1.6, n_range=16, n_azimuth=24)
    out = AquaBevNet(TINY, small).eval()(torch.randn(1, 3, 40, 64))
    assert out["bev"].shape == (1, len(FIELDS), 32, 32) and out["polar"].shape[2:] == (16, 24)


def test_polar_to_cartesian_resampling_uses_the_bus_geometry() -> None:
    """A ramp over range bins (value = bin index) lands on each cell at r/Δr − 0.5; one over azimuth at the
    cell's bearing: bilinear resampling of linear ramps is exact, so this pins the geometry to the cell."""
    g = DEFAULT_GRID
    net = AquaBevNet(TINY)
    r_idx = torch.arange(g.n_range, dtype=torch.float32).view(1, 1, -1, 1).expand(1, 1, g.n_range, g.n_azimuth)
    a_idx = torch.arange(g.n_azimuth, dtype=torch.float32).view(1, 1, 1, -1).expand(1, 1, g.n_range, g.n_azimuth)
    bev_r = net.to_bev(r_idx.contiguous())[0, 0].numpy()
    bev_a = net.to_bev(a_idx.contiguous())[0, 0].numpy()
    r, th = g.cell_polar
    half = math.radians(g.hfov_deg) / 2
    fan = g.in_fov()
    rr, aa = r / g.dr_m - 0.5, (th + half) / (2 * half) * g.n_azimuth - 0.5
    inner = fan & (rr >= 0) & (rr <= g.n_range - 1) & (aa >= 0) & (aa <= g.n_azimuth - 1)
    assert inner.sum() > 1000
    np.testing.assert_allclose(bev_r[inner], rr[inner], atol=1e-3)
    np.testing.assert_allclose(bev_a[inner], aa[inner], atol=1e-3)
    assert np.all(bev_r[~fan] == OUTSIDE_LOGIT)
    # the cell's polar bin (bus/bev_grid.py) is the one the resampling reads most from
    ri, ai = g.polar_index_of_cells()
    ok = inner & (ri >= 0)
    assert np.all(np.abs(bev_r[ok] - ri[ok]) <= 0.5 + 1e-3) and np.all(np.abs(bev_a[ok] - ai[ok]) <= 0.5 + 1e-3)


def test_left_image_columns_are_left_rays() -> None:
    q = PolarQueries(8, 4, 6, 2, feat_h=5, feat_w=12).eval()
    f = torch.randn(1, 8, 5, 12)
    base = q(f)
    f2 = f.clone()
    f2[..., :2] += 5.0  # the two left-most feature columns: the band of ray 0 only
    changed = (q(f2) - base).abs().amax(dim=(0, 1, 2)) > 1e-6
    assert changed.tolist() == [True, False, False, False, False, False]


def test_range_processing_is_causal() -> None:
    c = CausalRange(8, 2, 3).eval()
    x = torch.randn(1, 8, 16, 6)
    y = c(x)
    x2 = x.clone()
    x2[:, :, 10:] += 3.0  # far bins change
    y2 = c(x2)
    assert torch.allclose(y[:, :, :10], y2[:, :, :10])
    assert not torch.allclose(y[:, :, 10:], y2[:, :, 10:])
