"""Training configuration: one TOML file per ablation arm (perception/training/configs/*.toml).

Typed structs reject unknown keys and wrong types; a ConfigError names the file, the key, the problem.
"""

from __future__ import annotations

import hashlib
import tomllib
from pathlib import Path
from typing import Literal

import msgspec


class ConfigError(Exception):
    pass


class ModelSection(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    input_w: int = 160
    input_h: int = 96
    width: int = 48
    encoder: list[int] = msgspec.field(default_factory=lambda: [16, 32, 48])
    heads: int = 4
    causal_layers: int = 2
    causal_kernel: int = 3


class TrainSection(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    batch_size: int = 16
    lr: float = 2e-3
    weight_decay: float = 1e-4
    threads: int = 2  # torch intra-op threads: the training machine is shared
    base_epochs: int = 4  # stage 1: base AquaBEV on occupancy
    teacher_epochs: int = 4  # the depth-fed teacher (only when weights.distill > 0)
    nav_epochs: int = 4  # stage 2: AquaBEV-Nav fields with the anchor and the objectives
    max_steps: int = 0  # per stage; 0 = whole epochs (smoke runs set a few)
    flip: bool = True  # mirror image columns, rays and BEV columns together
    limit_frames: int = 0  # 0 = all frames of the split
    frame_stride: int = 1  # keep every n-th frame of the training split (consecutive frames are near copies)
    # BatchNorm's running statistics kept as the starting weights have them (its scale and shift still learn):
    # for fine-tuning, where batches of another water would move the statistics every input is normalised by
    freeze_norm_stats: bool = False


class TaskSection(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """Weights of the per-field task losses (masked BCE) in stage 2, and positive-class weights."""

    occupancy: float = 0.0
    structure: float = 1.0
    target: float = 1.0
    observability: float = 1.0
    pos_weight_structure: float = 3.0
    pos_weight_target: float = 2.0
    pos_weight_occupancy: float = 3.0


class WeightSection(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    anchor: float = 1.0  # λa, as the paper
    # what L_anchor holds to the frozen base model: "occupancy" (the paper), or "unlabelled": occupancy, plus the
    # heads the training set cannot supervise (target everywhere, structure where the set observed nothing), for
    # fine-tuning on sonar labels, which have no target and observe only part of the view (docs/perception.md)
    anchor_heads: Literal["occupancy", "unlabelled"] = "occupancy"
    range_ce: float = 0.2  # the auxiliary range-classification head (kept by the paper's ablation)
    rad: float = 0.0  # λr
    sfp: float = 0.0  # λs
    tgt: float = 0.0  # λt
    distill: float = 0.0  # λd
    sfp_d_max_m: float = 1.0  # D_max of L_sfp
    tgt_ref_range_m: float = 5.0  # the azimuth term of L_tgt is in metres at this range


class DepthSection(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """The monocular depth network of the learned-depth front end (kind = "depth")."""

    epochs: int = 6
    width: int = 24  # channels of the first encoder stage
    max_depth_m: float = 8.0  # depth is clipped here (water, far returns)


class TrainConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    arm: str
    kind: Literal["bev", "depth"] = "bev"
    description: str = ""
    depth: DepthSection = msgspec.field(default_factory=DepthSection)
    model: ModelSection = msgspec.field(default_factory=ModelSection)
    train: TrainSection = msgspec.field(default_factory=TrainSection)
    task: TaskSection = msgspec.field(default_factory=TaskSection)
    weights: WeightSection = msgspec.field(default_factory=WeightSection)


def load(path: Path) -> tuple[TrainConfig, str]:
    """(config, sha256 of the file's text)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise ConfigError(f"{path}: cannot read: {e.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML: {e}") from None
    try:
        cfg = msgspec.convert(data, TrainConfig, strict=True)
    except msgspec.ValidationError as e:
        raise ConfigError(f"{path}: {e}") from None
    return cfg, hashlib.sha256(text.encode()).hexdigest()


def to_dict(cfg: TrainConfig) -> dict:
    return msgspec.to_builtins(cfg)


def from_dict(d: dict) -> TrainConfig:
    return msgspec.convert(d, TrainConfig)
