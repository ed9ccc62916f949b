"""One owner of the autopilot state (vehicle/autopilot_state.py): a heartbeat is decoded once, into one record,
which the link, the telemetry decoder and the service all read; a full receive queue is counted in the vehicle's
health; one ArduSub mode table, pymavlink's names and numbers, shared by the link and the emulator.

Messages are real MAVLink bytes (pymavlink's encoder, as ArduSub's 1/1 sends them) parsed by the link's own
datagram parser, and handed to the link as its thread would."""

from __future__ import annotations

from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from bus.clock import FollowedClock
from tests.ardusub_helpers import free_udp_port, profile_with, vehicle_config
from vehicle import modes
from vehicle.link import Link, parse_datagram
from vehicle.telemetry import TelemetryDecoder


class _Sink:
    def write(self, _buf: bytes) -> None:
        pass


def _wire(*encoded: Any, src: tuple[int, int] = (1, 1)) -> list[Any]:
    """The messages as the link's parser reads them off one datagram."""
    enc = mavlink.MAVLink(_Sink(), srcSystem=src[0], srcComponent=src[1])
    data = b"".join(bytes(m.pack(enc)) for m in encoded)
    return parse_datagram(mavlink.MAVLink(_Sink()), data)


def _heartbeat(mode: int, armed: bool, status: int = mavlink.MAV_STATE_ACTIVE) -> Any:
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_SUBMARINE, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, modes.base_mode(mode, armed), mode, status, 3
    )


def _link(clock: FollowedClock, **kw: Any) -> Link:
    return Link(vehicle_config(free_udp_port()), clock, **kw)  # not opened: messages are handed to it directly


def test_a_heartbeat_arriving_once_updates_exactly_one_record_read_by_link_and_decoder() -> None:
    clock = FollowedClock("manual")
    clock.set_ns(5_000_000_000)
    link = _link(clock)
    dec = TelemetryDecoder(1, 1, autopilot=link.state)
    (hb,) = _wire(_heartbeat(modes.GUIDED, armed=True))
    link._on_message(hb)  # the link thread's receive path
    msg, t = link.inbox.get_nowait()
    dec.feed(msg, t)  # the service's decode of the same message
    assert link.state.heartbeats == 1  # decoded once, not once per reader
    assert dec.autopilot is link.state  # no second record
    assert link.up and link.state.mode == modes.GUIDED and link.state.armed is True
    assert dec.armed and dec.mode == "GUIDED" and dec.last_heartbeat_ns == 5_000_000_000
    st = dec.state(6_000_000_000, link.up)
    assert st.armed and st.mode == "GUIDED" and st.link.heartbeat_age_s == pytest.approx(1.0)
    assert dec.counts["HEARTBEAT"] == 1 and dec.packets == 1  # still counted as telemetry packets
    # the next heartbeat changes the one record, and everybody sees it
    (hb2,) = _wire(_heartbeat(modes.MANUAL, armed=False))
    link._on_message(hb2)
    assert link.state.heartbeats == 2 and not dec.armed and dec.mode == "MANUAL"
    events = [link.events.get_nowait() for _ in range(link.events.qsize())]
    texts = [e.text for e in events if e.kind == "autopilot"]
    assert texts == ["armed", "mode GUIDED", "disarmed", "mode MANUAL"]
    assert [e.kind for e in events].count("up") == 1


def test_only_the_autopilots_own_submarine_heartbeat_is_the_state() -> None:
    clock = FollowedClock("manual")
    clock.set_ns(1_000_000_000)
    link = _link(clock)
    for m in _wire(_heartbeat(modes.GUIDED, True), src=(1, 194)) + _wire(
        mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3)
    ):
        link._on_message(m)  # BlueOS's 1/194 heartbeat, and a GCS-type one claiming 1/1
    assert link.state.heartbeats == 0 and link.state.mode is None and not link.up


def test_status_texts_and_failsafes_live_in_the_record() -> None:
    clock = FollowedClock("manual")
    clock.set_ns(1_000_000_000)
    link = _link(clock)
    dec = TelemetryDecoder(1, 1, autopilot=link.state)
    for m in _wire(_heartbeat(modes.GUIDED, True, mavlink.MAV_STATE_CRITICAL),
                   mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_CRITICAL, b"Lost manual control", 0, 0)):
        link._on_message(m)
    assert link.state.last_text[1] == "Lost manual control"  # what a refused command is explained with
    assert dec.state(2_000_000_000, True).failsafe == ["pilot_input"]
    (ok,) = _wire(_heartbeat(modes.GUIDED, True, mavlink.MAV_STATE_ACTIVE))
    link._on_message(ok)
    assert dec.state(3_000_000_000, True).failsafe == []


def test_a_standalone_decoder_owns_and_feeds_its_record() -> None:
    dec = TelemetryDecoder(1, 1)
    (hb,) = _wire(_heartbeat(modes.POSHOLD, True))
    assert dec.feed(hb, 10) == ["armed", "mode POSHOLD"]
    assert dec.autopilot.heartbeats == 1 and dec.mode == "POSHOLD" and dec.armed


def test_a_full_receive_queue_is_counted_in_the_vehicles_health(router: str) -> None:
    from vehicle.service import VehicleService

    clock = FollowedClock("manual")
    clock.set_ns(1_000_000_000)
    link = _link(clock, inbox_size=2)
    msgs = _wire(*(mavlink.MAVLink_attitude_message(i, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0) for i in range(5)))
    for m in msgs:
        link._on_message(m)
    assert link.inbox.qsize() == 2 and link.state.dropped == 3
    port = free_udp_port()
    svc = VehicleService(link=link, clock=clock, config=profile_with(vehicle_config(port)))
    try:
        assert "mavlink_inbox_dropped" not in svc.health().counters
        svc._publish_state()
        assert svc.health().counters["mavlink_inbox_dropped"] == 3
        # the service reads the link's record: a heartbeat the link took shows in what the service publishes
        (hb,) = _wire(_heartbeat(modes.GUIDED, True))
        link._on_message(hb)
        assert svc.link_mode() == "GUIDED" and svc.decoder.state(clock.now_ns(), link.up).armed
        assert link.state.dropped == 4  # the queue is still full: the heartbeat counts, and still decoded
        svc._publish_state()
        assert svc.health().counters["mavlink_inbox_dropped"] == 4
    finally:
        link.close()
        svc.close()


def test_the_mode_table_round_trips_every_ardusub_mode_and_is_shared_with_the_emulator() -> None:
    from pymavlink import mavutil

    from sim_shim.ardusub import modes as emu_modes
    from sim_shim.ardusub.autopilot import ArduSubEmulator

    sub_modes = {k: v.name for k, v in mavlink.enums["SUB_MODE"].items() if not v.name.endswith("ENUM_END")}
    assert set(modes.BY_NUMBER) == set(sub_modes)  # every mode the dialect knows, nothing more
    for number, m in modes.BY_NUMBER.items():
        assert modes.number_of(modes.name_of(number)) == number
        assert modes.number_of(sub_modes[number].removeprefix("SUB_MODE_")) == number  # pymavlink's spelling too
        if number in mavutil.mode_mapping_sub:
            assert m.name == mavutil.mode_mapping_sub[number]  # pymavlink's names where it has them
    assert emu_modes.MODES is modes.MODES and emu_modes.BY_NUMBER is modes.BY_NUMBER
    assert emu_modes.base_mode is modes.base_mode
    emu = ArduSubEmulator([])
    assert emu.mode_name == "MANUAL" and modes.name_of(emu.mode) == "MANUAL"
    assert modes.base_mode(modes.POSHOLD, True) == 217 and modes.base_mode(modes.MANUAL, False) == 81
    with pytest.raises(modes.UnknownMode):
        modes.number_of("HOVER")


def test_wire_constants_are_pymavlinks() -> None:
    from vehicle import link as L

    assert (L.CMD_ARM, L.CMD_SET_MODE, L.CMD_INTERVAL, L.CMD_REQUEST_MSG, L.SET_MODE_MSG_ID) == (400, 176, 511, 512, 11)
    assert (L.MASK_POS_YAW, L.MASK_POS, L.MASK_VEL_YAW, L.MASK_VEL_YAW_RATE, L.MASK_VEL, L.MASK_POS_VEL_YAW,
            L.MASK_POS_VEL) == (0x9F8, 0xDF8, 0x9C7, 0x5C7, 0xDC7, 0x9C0, 0xDC0)
    assert L.RESULTS[4] == "FAILED" and L.RESULTS[6] == "CANCELLED" and len(L.RESULTS) == 10
