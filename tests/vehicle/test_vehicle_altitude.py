"""Altitude above the seabed: the ArduSub emulator's downward rangefinder (DISTANCE_SENSOR, as ArduSub re-emits
a Ping sonar's or a DVL's reading) → the vehicle's decoder → `vehicle/state.altitude_m`."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle.telemetry import ALTITUDE_FRESH_NS, TelemetryDecoder


def _from_autopilot(msg):  # type: ignore[no-untyped-def]
    msg._header = mavlink.MAVLink_header(0, srcSystem=1, srcComponent=1)
    return msg


def _distance(cm: int, orientation: int = 25, lo: int = 30, hi: int = 3000):  # type: ignore[no-untyped-def]
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    return _from_autopilot(mav.distance_sensor_encode(0, lo, hi, cm, 1, 1, orientation, 255))


def test_downward_rangefinder_gives_the_altitude_and_goes_stale():
    dec = TelemetryDecoder()
    assert dec.state(0, True).altitude_m is None  # no rangefinder: no altitude
    dec.feed(_distance(142), 1_000)
    assert dec.state(2_000, True).altitude_m == pytest.approx(1.42)
    assert dec.state(1_000 + ALTITUDE_FRESH_NS + 1, True).altitude_m is None  # an old reading is no reading


def test_other_orientations_and_readings_at_the_limits_are_not_altitudes():
    dec = TelemetryDecoder()
    dec.feed(_distance(142, orientation=0), 1)  # forward-looking: an obstacle distance, not the seabed
    assert dec.state(2, True).altitude_m is None
    dec.feed(_distance(3000), 3)  # at max_distance: out of range
    assert dec.state(4, True).altitude_m is None
    dec.feed(_distance(30), 5)  # at min_distance
    assert dec.state(6, True).altitude_m is None


def test_the_simulators_autopilot_reports_the_seabed_below_it():
    from sim_shim.ardusub import telemetry
    from sim_shim.ardusub.autopilot import ArduSubEmulator
    from sim_shim.config import SimConfig
    from sim_shim.embedded_ardusub import SimVehicle
    from sim_shim.simulator import Simulator

    sim = Simulator(SimConfig(world="L-1"), render=False)
    try:
        emu = ArduSubEmulator([], SimVehicle(sim))
        n, e, d = sim.vehicle.state().position_ned
        truth = float(sim.world.seabed.depth_at([n], [e])[0] - d)
        assert 0.5 < truth < 6.0  # the emulator put the vehicle at its start, the surface
        (msg,) = telemetry.build(emu.mav, emu.snapshot(altitude=True), "DISTANCE_SENSOR")
        assert msg.orientation == 25 and msg.current_distance == round(truth * 100)
        dec = TelemetryDecoder()
        dec.feed(_from_autopilot(msg), 10)
        assert dec.state(11, True).altitude_m == pytest.approx(truth, abs=0.006)
        from sim_shim.ardusub.streams import GROUP_OF

        assert GROUP_OF["DISTANCE_SENSOR"] == "EXTRA3"  # streamed as ArduSub streams it
    finally:
        sim.close()
    # a vehicle model that knows no seabed (the standalone emulator's kinematic model) sends none
    bare = ArduSubEmulator([])
    assert telemetry.build(bare.mav, bare.snapshot(altitude=True), "DISTANCE_SENSOR") == []
