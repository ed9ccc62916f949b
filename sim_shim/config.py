"""The `[sim]` profile table: which world, camera, water, sonar and physics settings the simulator uses."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Literal

import msgspec

from sim_shim.ardusub import faults as ardusub_faults
from sim_shim.jerlov import JERLOV_TYPES
from sim_shim.sonar3d15 import faults as sonar_faults

# The BlueROV2 low-light HD camera at its native 1280×720, with the 80° horizontal FOV the BEV grid assumes.
BASE_WIDTH, BASE_HEIGHT = 1280, 720
BASE_FX = (BASE_WIDTH / 2) / math.tan(math.radians(80.0) / 2)

WaterType = Literal["ocean", "coastal", "turbid", "pool"]


class SimFaults(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """`[sim.faults]`: faults the simulator injects into its embedded emulators, so a closed-loop run (a dry run)
    meets them as the vehicle would. Times are simulated seconds since the simulator's first step. They are the
    standalone emulators' own fault models (sim_shim/ardusub/faults.py, sim_shim/sonar3d15/faults.py; the same
    as their CLI flags), built by `mavlink()` and `sonar()`. The defaults inject nothing."""

    link_cut_at_s: float | None = None  # the MAVLink link is cut (nothing in, nothing out) from here ...
    link_cut_for_s: float = 0.0  # ... for this long
    mavlink_drop: float = 0.0  # fraction of MAVLink packets dropped, each direction (seeded)
    mavlink_corrupt: float = 0.0  # fraction of outgoing packets with a flipped payload byte (bad CRC)
    mavlink_delay_s: float = 0.0  # extra latency on outgoing packets ...
    mavlink_delay_fraction: float = 0.0  # ... on this fraction of them (0 with a delay: all)
    sonar_dropout_at_s: float | None = None  # the sonar sends no datagram from here ...
    sonar_dropout_for_s: float = 0.0  # ... for this long
    sonar_datagrams: str = ""  # datagram faults as the sonar emulator's --faults: "corrupt_crc=0.1,truncate=0.05"
    seed: int = 0  # of every random fault, so a run is repeatable

    def __post_init__(self) -> None:
        for name in ("link_cut_at_s", "link_cut_for_s", "mavlink_delay_s", "sonar_dropout_at_s",
                     "sonar_dropout_for_s"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: must be a time >= 0 s, found {v}")
        for name in ("mavlink_drop", "mavlink_corrupt", "mavlink_delay_fraction"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"{name}: expected a fraction in [0, 1], found {v}")
        try:
            self.sonar()
        except ValueError as e:
            raise ValueError(f"sonar_datagrams: {e}") from None

    def mavlink(self) -> ardusub_faults.FaultConfig:
        """The ArduSub emulator's FaultConfig (sim_shim/ardusub/faults.py)."""
        return ardusub_faults.FaultConfig(drop=self.mavlink_drop, delay_s=self.mavlink_delay_s,
                           delay_fraction=self.mavlink_delay_fraction, corrupt=self.mavlink_corrupt,
                           cut_at_s=self.link_cut_at_s, cut_for_s=self.link_cut_for_s, seed=self.seed)

    def sonar(self) -> sonar_faults.FaultConfig:
        """The Sonar 3D-15 emulator's FaultConfig (sim_shim/sonar3d15/faults.py)."""
        return replace(sonar_faults.FaultConfig.parse(self.sonar_datagrams), dropout_at_s=self.sonar_dropout_at_s,
                       dropout_for_s=self.sonar_dropout_for_s, seed=self.seed)

    def any(self) -> bool:
        return self != SimFaults()


class SimConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    world: str = "L-1"  # world id TOPOLOGY-SEED (L, S, O, K, E) or `pool`
    camera_rate_hz: float = 10.0
    camera_width: int = 320
    camera_height: int = 180
    # Intrinsics in pixels; None: the BlueROV2's 1280×720 intrinsics scaled to camera_width × camera_height.
    camera_fx: float | None = None
    camera_fy: float | None = None
    jpeg_quality: int = 85
    water_type: WaterType = "coastal"
    visibility_m: float | None = None  # None: the water type's own; else scales attenuation to this visibility
    # A Jerlov water type (I IA IB II III 1C 3C 5C 7C): the camera's image is formed with the datasets' appearance
    # model (sim_shim/appearance.py) in one look of that type, drawn once from `seed` (sim_shim/camera.py
    # JerlovLook), instead of water_type's. None: water_type's look, as before.
    jerlov: str | None = None
    lights: bool = False  # vehicle lamps: light falloff with range and off-axis angle
    sonar_rate_hz: float = 5.0  # 0 disables the sonar rays
    sonar_mode: Literal["low-frequency", "high-frequency"] = "low-frequency"
    physics_dt_s: float = 0.002
    speed: float = 1.0  # cap on sim time / wall time; 0 = as fast as the CPU allows
    truth_rate_hz: float = 10.0
    # the simulator's ticks per simulated second; free-running, each sends sim/clock; synchronous, sim/clock goes
    # out at each camera frame and at least every 50 ms of sim time (sim_shim/service.py)
    clock_rate_hz: float = 100.0
    seed: int = 0  # sensor noise
    # "ardusub": the ArduSub emulator runs inside the simulator and flies the MuJoCo vehicle over MAVLink on
    # autopilot_mavlink (then the standalone `ardusub` process must not run); "none": nothing flies it.
    autopilot: Literal["none", "ardusub"] = "none"
    autopilot_mavlink: list[str] = msgspec.field(default_factory=lambda: ["udpout:127.0.0.1:14550"])
    # "HOST:PORT": the Sonar 3D-15 emulator runs inside the simulator, serving its HTTP API there and sending
    # RIP2 packets of the simulator's ray-cast images (then the standalone `sonar3d15` process must not run).
    sonar_emulator: str = ""
    # Ground-truth images: `sim/depth` and `sim/segmentation` for every camera frame, with camera/image's stamp
    # (the depth of the frame's own render; segmentation costs one more render pass per frame).
    truth_images: bool = False
    # The truth front end (`aquabev dry-run --frontend truth`): `perception/bev` of every camera frame, with
    # camera/image's stamp, from the world geometry (the dataset's geometry labels of that view: perfect
    # structure, target and observability). Then no perception process may publish perception/bev.
    truth_bev: bool = False
    # Synchronous mode: after each camera frame the simulator waits until every node named here has answered
    # it on sim/sync (perception: its perception/bev is out; mission: it fused the frame and ran its control
    # step; vehicle, with [vehicle].sync: it took the frame's MAVLink packets before the frame and sent its
    # setpoints after it; docs/architecture.md), so no consumer ever misses a frame, whatever the machine's
    # speed. Empty: free-running.
    sync_nodes: list[str] = msgspec.field(default_factory=list)
    sync_timeout_s: float = 30.0  # wall seconds to wait for an answer before going on without it (counted)
    faults: SimFaults = msgspec.field(default_factory=SimFaults)  # `[sim.faults]`: none by default

    def __post_init__(self) -> None:
        for name in ("camera_rate_hz", "physics_dt_s", "truth_rate_hz", "clock_rate_hz"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name}: must be > 0, found {getattr(self, name)}")
        for name in ("sonar_rate_hz", "speed"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: must be >= 0, found {getattr(self, name)}")
        if not (16 <= self.camera_width <= 1920 and 16 <= self.camera_height <= 1080):
            raise ValueError(f"camera_width: {self.camera_width}×{self.camera_height} is outside 16..1920 × 16..1080")
        if not 1 <= self.jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality: must be 1..100, found {self.jpeg_quality}")
        if self.visibility_m is not None and self.visibility_m <= 0:
            raise ValueError(f"visibility_m: must be > 0, found {self.visibility_m}")
        if self.jerlov is not None:
            if self.jerlov not in JERLOV_TYPES:
                raise ValueError(f"jerlov: unknown Jerlov water type {self.jerlov!r}; known: {', '.join(JERLOV_TYPES)}")
            if self.visibility_m is not None:
                raise ValueError("jerlov: the Jerlov type sets the water's attenuation; leave visibility_m unset")
        fx, fy = self.intrinsics()[:2]
        if abs(fx - fy) > 1e-3 * fx:
            raise ValueError(f"camera_fy: MuJoCo cameras have square pixels; fx={fx:g} and fy={fy:g} differ")
        if self.sonar_emulator:
            host, _, port = self.sonar_emulator.rpartition(":")
            if not host or not port.isdigit() or not 0 < int(port) < 65536:
                raise ValueError(f"sonar_emulator: expected HOST:PORT, found {self.sonar_emulator!r}")
        if not 0.001 <= self.physics_dt_s <= 0.02:
            raise ValueError(f"physics_dt_s: must be in 0.001..0.02, found {self.physics_dt_s}")

    def intrinsics(self) -> tuple[float, float, float, float]:
        """(fx, fy, cx, cy) in pixels of the rendered image; the principal point is the image centre."""
        s = self.camera_width / BASE_WIDTH
        fx = self.camera_fx if self.camera_fx is not None else BASE_FX * s
        fy = self.camera_fy if self.camera_fy is not None else fx
        return fx, fy, self.camera_width / 2, self.camera_height / 2

    def hfov_deg(self) -> float:
        fx = self.intrinsics()[0]
        return math.degrees(2 * math.atan(self.camera_width / 2 / fx))

    def vfov_deg(self) -> float:
        fy = self.intrinsics()[1]
        return math.degrees(2 * math.atan(self.camera_height / 2 / fy))
