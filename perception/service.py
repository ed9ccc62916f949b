"""`python -m perception`: the inference service. Subscribes `camera/image` (newest frame only), runs the
BEV core and publishes `perception/bev` (stamped with the image's time) and `perception/latency`.

A bad frame (corrupt JPEG, wrong size or format) is a counted skip (`skipped_<reason>` in health); a
missing or invalid model puts the service in state `error`, skips frames (`skipped_no_model`) and retries
the model every `model_retry_s`, so dropping a good model in place recovers it without a restart.
"""

from __future__ import annotations

import time
from typing import Any

from bus import messages
from bus.clock import Clock
from bus.service import Service
from bus.session import Bus
from perception.bev import BevCore, BevModel, FrameError, ModelError, stamp_of
from perception.config import PerceptionConfig

NAME = "perception"


class PerceptionService(Service):
    def __init__(
        self,
        bus: Bus | None = None,
        clock: Clock | None = None,
        config: Any = None,
        model_path: str | None = None,
    ):
        super().__init__(NAME, bus, clock, config)
        self.cfg: PerceptionConfig = getattr(self.profile, "perception", None) or PerceptionConfig()
        self.model_path = model_path or str(self.cfg.model_path())
        self.core: BevCore | None = None
        self._warned: set[str] = set()
        self.load_model()
        self.every(self.cfg.model_retry_s, self._retry_model, wall=True)
        self.subscribe("camera/image", self.on_image, latest_only=True)

    def load_model(self) -> None:
        try:
            model = BevModel(self.model_path, threads=self.cfg.threads)
        except ModelError as e:
            if self.state != "error" or str(e) != self.last_error:
                self.log("error", f"model not loaded: {e}")
            self.last_error = str(e)
            self.state = "error"
            return
        self.core = BevCore(model)
        self.state = "ok"
        info = model.info
        self.log(
            "info",
            f"model {self.model_path} loaded: arm {info.arm!r}, input {info.input_hw[1]}x"
            f"{info.input_hw[0]}, {self.cfg.threads} threads",
        )

    def _retry_model(self) -> None:
        if self.core is None:
            self.load_model()

    def on_image(self, msg: Any) -> None:
        if self.core is None:
            self.count("skipped_no_model")
            return
        t0 = time.perf_counter()
        try:
            grid = self.core.process(msg)
        except FrameError as e:
            self.count(f"skipped_{e.reason}")
            if e.reason not in self._warned:  # one line per kind of fault; the counters carry the rest
                self._warned.add(e.reason)
                self.log("warning", f"skipping frame at {stamp_of(msg)}: {e}")
            return
        self.publish("perception/bev", grid)
        ms = (time.perf_counter() - t0) * 1e3
        self.publish(
            "perception/latency", messages.Latency(stamp_ns=stamp_of(msg), service=NAME, latency_ms=ms)
        )
        self.count("frames")


def main(
    bus: Bus | None = None, clock: Clock | None = None, config: Any = None, argv: list[str] | None = None
) -> int:
    import argparse
    import sys

    from aquabev.profile import ProfileError
    from bus.session import BusError

    ap = argparse.ArgumentParser(prog="python -m perception", description=__doc__.split("\n\n")[0])
    ap.add_argument("--profile", help="profile name or path (default: $AQUABEV_PROFILE, else sim)")
    ap.add_argument("--model", help="ONNX model to serve (default: the profile's [perception].model)")
    args = ap.parse_args(argv)
    try:
        if config is None and args.profile:
            from aquabev import profile as profile_mod

            config = profile_mod.load(args.profile)
        svc = PerceptionService(bus, clock, config, model_path=args.model)
    except ProfileError as e:
        print(f"perception: profile error: {e}", file=sys.stderr)
        return 2
    except BusError as e:
        print(f"perception: bus error: {e}", file=sys.stderr)
        return 3
    return svc.run()
