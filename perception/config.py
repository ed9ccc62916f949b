"""`[perception]` profile table: the inference model and threads, the camera source and intrinsics."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import msgspec

from perception import rtp_source

REPO = Path(__file__).resolve().parents[1]


class CameraConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    # A device index ("0"), a file path or a stream URL OpenCV opens (rtsp://...), or BlueOS's UDP stream
    # (RTP H.264) as "rtp-h264://ADDRESS:PORT[?pt=96]", received through PyAV (perception/rtp_source.py).
    source: str = "0"
    width: int = 640  # frames are resized to this size; the intrinsics below are for it
    height: int = 360
    fx: float = 381.4
    fy: float = 381.4
    cx: float = 320.0
    cy: float = 180.0
    distortion_model: str = "plumb_bob"
    distortion: list[float] = msgspec.field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0, 0.0])
    fps: float = 10.0  # publish rate (the newest frame captured)
    jpeg_quality: int = 85
    loop: bool = False  # a file source restarts at its end
    frame_id: str = "camera"
    stream_timeout_s: float = 5.0  # rtp-h264: no frame for this long is reported (state error); still listening

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError("camera: width and height must be positive")
        if self.fps <= 0:
            raise ValueError("fps: must be positive")
        if not 1 <= self.jpeg_quality <= 100:
            raise ValueError("jpeg_quality: must be within 1..100")
        if self.stream_timeout_s <= 0:
            raise ValueError("stream_timeout_s: must be positive")

        if rtp_source.is_rtp(self.source):
            try:
                rtp_source.parse(self.source)
            except rtp_source.SourceError as e:
                raise ValueError(f"source: {e}") from None


class PerceptionConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    # What produces perception/bev: "aquabev-nav" (model), "aquabev" (base_model: the base arm),
    # "depth" (the learned-depth front end on depth_model, targets from sim/segmentation of the same
    # stamp), "oracle" (sim/depth + sim/segmentation: the simulator's truth, no model file).
    frontend: Literal["aquabev-nav", "aquabev", "depth", "oracle"] = "aquabev-nav"
    model: str = "perception/models/aquabev_nav.onnx"  # relative paths are relative to the repository
    base_model: str = "perception/models/aquabev_base.onnx"
    depth_model: str = "perception/models/depth_net.onnx"
    threads: int = 2  # onnxruntime intra-op threads
    model_retry_s: float = 5.0  # a missing or invalid model is retried this often; frames are skipped meanwhile
    sync_window_s: float = 0.5  # depth/oracle: a frame whose partners lag more than this (stamps) is skipped
    sync_max_pending: int = 8  # depth/oracle: stamps held while waiting for their partners
    # Synchronous mode ([sim].sync_nodes names "perception"): every camera frame is processed (none dropped
    # for a newer one), and each is answered on sim/sync once its perception/bev is out or it was skipped.
    sync: bool = False
    inject_delay_s: float = 0.0  # tests only: sleep this long per frame (a slow machine, for the sync tests)
    camera: CameraConfig = msgspec.field(default_factory=CameraConfig)

    def __post_init__(self) -> None:
        if self.threads < 1:
            raise ValueError("threads: must be at least 1")
        if self.sync_window_s < 0 or self.sync_max_pending < 1:
            raise ValueError("sync_window_s must be >= 0 and sync_max_pending >= 1")

    def model_path(self) -> Path:
        """The file the configured front end loads."""
        name = {"aquabev": self.base_model, "depth": self.depth_model}.get(self.frontend, self.model)
        p = Path(name)
        return p if p.is_absolute() else REPO / p
