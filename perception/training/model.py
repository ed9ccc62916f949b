"""The AquaBEV-Nav network (PyTorch): image → polar feature field F(θ, r) → BEV fields.

Trunk, as the paper and our reading of it (docs/coral-and-aquabev.md):
  1. a small CNN image encoder (sized for CPU inference, not ConvNeXt-B);
  2. polar queries: one ray per azimuth bin, each tied to an image column band; the ray's range
     queries (learned, one per range bin) cross-attend to the features of that column, bottom to top;
  3. causal processing along range: convolutions that see only nearer range bins (left padding in r);
  4. heads in polar space (occupancy, structure, target, observability logits, plus the auxiliary
     range-classification head over "first occupied range bin or none");
  5. differentiable polar-to-Cartesian resampling (grid_sample) onto the local BEV grid.
The grid geometry (range bins, azimuth span, cells) comes only from `bus/bev_grid.py`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from bus.bev_grid import DEFAULT_GRID, BevGrid

FIELDS = ("occupancy", "structure", "target", "observability")  # polar/BEV head channels, in order
OUTSIDE_LOGIT = -12.0  # cells outside the polar fan: the camera never sees them
MEAN = (0.485, 0.456, 0.406)
STD = (0.229, 0.224, 0.225)


@dataclass
class ModelConfig:
    input_w: int = 160  # the network's input size; the camera image is resized to it in the graph
    input_h: int = 96
    in_channels: int = 3  # 3: RGB student; 4: RGB + depth teacher (training only)
    width: int = 48  # feature channels of the polar field
    encoder: list[int] = field(default_factory=lambda: [16, 32, 48])  # channels per stride-2 stage
    heads: int = 4  # attention heads of the polar queries
    causal_layers: int = 2
    causal_kernel: int = 3

    @classmethod
    def from_dict(cls, d: dict) -> ModelConfig:
        return cls(**d)

    def to_dict(self) -> dict:
        return asdict(self)


def _block(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, stride=2, padding=1, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
        nn.Conv2d(cout, cout, 3, padding=1, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class Encoder(nn.Module):
    def __init__(self, cin: int, chans: list[int], out: int):
        super().__init__()
        layers, c = [], cin
        for ch in chans:
            layers.append(_block(c, ch))
            c = ch
        self.body = nn.Sequential(*layers)
        self.proj = nn.Conv2d(c, out, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.proj(self.body(x))


def column_bands(feat_w: int, n_az: int) -> np.ndarray:
    """(feat_w, n_az) weights: ray a averages the feature columns overlapping [a, a+1)·feat_w/n_az."""
    m = np.zeros((feat_w, n_az), np.float32)
    for a in range(n_az):
        lo, hi = a * feat_w / n_az, (a + 1) * feat_w / n_az
        for c in range(int(math.floor(lo)), min(feat_w, int(math.ceil(hi)))):
            m[c, a] = max(0.0, min(hi, c + 1) - max(lo, c))
    return m / m.sum(axis=0, keepdims=True)


def feature_size(h: int, w: int, stages: int) -> tuple[int, int]:
    for _ in range(stages):
        h, w = (h + 1) // 2, (w + 1) // 2
    return h, w


class PolarQueries(nn.Module):
    """Each ray's range queries attend to the features of the image column band the ray maps to."""

    def __init__(self, d: int, n_range: int, n_az: int, heads: int, feat_h: int, feat_w: int):
        super().__init__()
        self.register_buffer("bands", torch.from_numpy(column_bands(feat_w, n_az)), persistent=False)
        self.n_az, self.heads, self.d = n_az, heads, d
        self.query = nn.Parameter(torch.randn(n_range, d) * 0.1)
        self.row_pe = nn.Parameter(torch.randn(feat_h, d) * 0.1)  # vertical position in the column
        self.k = nn.Linear(d, d)
        self.v = nn.Linear(d, d)
        self.out = nn.Linear(d, d)

    def forward(self, feat: torch.Tensor) -> torch.Tensor:
        b, d, h, _ = feat.shape
        # One column band per ray: image columns left→right are rays left→right (azimuth negative→positive).
        cols = feat @ self.bands  # (B, d, h, A): each ray averages its column band
        mem = cols.permute(0, 3, 2, 1).reshape(b * self.n_az, h, d) + self.row_pe[:h]
        k, v = self.k(mem), self.v(mem)  # (BA, h, d)
        q = self.query.unsqueeze(0).expand(b * self.n_az, -1, -1)  # (BA, R, d)
        nh, dh = self.heads, d // self.heads
        q = q.reshape(b * self.n_az, -1, nh, dh).transpose(1, 2)
        k = k.reshape(b * self.n_az, h, nh, dh).transpose(1, 2)
        v = v.reshape(b * self.n_az, h, nh, dh).transpose(1, 2)
        att = torch.softmax(q @ k.transpose(-1, -2) / math.sqrt(dh), dim=-1)  # (BA, nh, R, h)
        o = (att @ v).transpose(1, 2).reshape(b * self.n_az, -1, d)
        o = self.out(o)  # (BA, R, d)
        return o.reshape(b, self.n_az, -1, d).permute(0, 3, 2, 1)  # (B, d, R, A)


class CausalRange(nn.Module):
    """Residual convolutions over (range, azimuth) that see only the same or nearer range bins."""

    def __init__(self, d: int, layers: int, k: int):
        super().__init__()
        self.k = k
        self.convs = nn.ModuleList(nn.Conv2d(d, d, (k, 3)) for _ in range(layers))
        self.norms = nn.ModuleList(nn.BatchNorm2d(d) for _ in range(layers))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for conv, norm in zip(self.convs, self.norms, strict=True):
            y = F.pad(x, (1, 1, self.k - 1, 0))  # (az left, az right, range near, range far)
            x = x + F.relu(norm(conv(y)))
        return x


def polar_sampling_grid(grid: BevGrid) -> tuple[np.ndarray, np.ndarray]:
    """grid_sample coordinates (rows, cols, 2) mapping each BEV cell into the polar field, and the fan mask.

    The polar field is an image of height n_range (range bins, near→far) and width n_azimuth (left→right),
    with align_corners=False: bin i spans [i, i+1) in pixel units.
    """
    r, th = grid.cell_polar
    half = math.radians(grid.hfov_deg) / 2
    gx = (th + half) / (2 * half) * 2 - 1
    gy = r / grid.r_max_m * 2 - 1
    return np.stack([gx, gy], axis=-1).astype(np.float32), grid.in_fov()


class AquaBevNet(nn.Module):
    def __init__(self, cfg: ModelConfig | None = None, grid: BevGrid = DEFAULT_GRID):
        super().__init__()
        self.cfg = cfg or ModelConfig()
        self.grid = grid
        c = self.cfg
        feat_h, feat_w = feature_size(c.input_h, c.input_w, len(c.encoder))
        self.encoder = Encoder(c.in_channels, c.encoder, c.width)
        self.queries = PolarQueries(c.width, grid.n_range, grid.n_azimuth, c.heads, feat_h, feat_w)
        self.causal = CausalRange(c.width, c.causal_layers, c.causal_kernel)
        self.heads = nn.Conv2d(c.width, len(FIELDS), 1)
        self.range_head = nn.Conv2d(c.width, 1, 1)  # logit of "first hit in this bin" per (r, θ)
        self.none_head = nn.Linear(c.width, 1)  # logit of "no hit on this ray"
        sg, fan = polar_sampling_grid(grid)
        self.register_buffer("sample_grid", torch.from_numpy(sg)[None], persistent=False)
        self.register_buffer("fan", torch.from_numpy(fan.astype(np.float32))[None, None], persistent=False)

    def polar(self, x: torch.Tensor) -> torch.Tensor:
        """Normalised image (B, C, H, W) → polar feature field F (B, d, R, A)."""
        return self.causal(self.queries(self.encoder(x)))

    def to_bev(self, polar_logits: torch.Tensor) -> torch.Tensor:
        """Polar logits (B, F, R, A) → BEV logits (B, F, rows, cols) by bilinear resampling."""
        g = self.sample_grid.expand(polar_logits.shape[0], -1, -1, -1)
        bev = F.grid_sample(polar_logits, g, mode="bilinear", padding_mode="border", align_corners=False)
        return bev * self.fan + (1 - self.fan) * OUTSIDE_LOGIT

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        f = self.polar(x)
        polar = self.heads(f)  # (B, 4, R, A)
        rng = self.range_head(f)[:, 0]  # (B, R, A)
        none = self.none_head(f.mean(dim=2).transpose(1, 2)).transpose(1, 2)  # (B, 1, A)
        return {"polar": polar, "bev": self.to_bev(polar), "range_logits": torch.cat([rng, none], dim=1)}


def normalise(img: torch.Tensor) -> torch.Tensor:
    """uint8-valued RGB (B, 3, H, W) float → network input."""
    mean = torch.tensor(MEAN, dtype=img.dtype).view(1, 3, 1, 1) * 255
    std = torch.tensor(STD, dtype=img.dtype).view(1, 3, 1, 1) * 255
    return (img - mean) / std


def resize(img: torch.Tensor, h: int, w: int) -> torch.Tensor:
    """The one resize used in training and inside the exported graph (bilinear, half-pixel centres)."""
    return F.interpolate(img, size=(h, w), mode="bilinear", align_corners=False)
