"""The driver's HTTP side against the emulator's real HTTP server: bring-up, retries, 4xx/5xx, refusal.

And the service itself with the sonar unreachable or refusing: it keeps running, reports degraded
with a clear last_error, and recovers when the sonar comes back.
"""

from __future__ import annotations

import threading

import msgspec
import pytest

from sim_shim.sonar3d15.emulator import Sonar3D15Emulator  # noqa: E402
from sim_shim.sonar3d15.shots import RecordingSource  # noqa: E402
from sonar_driver.config import SonarConfig  # noqa: E402
from sonar_driver.http_client import SonarHttp, SonarHttpError  # noqa: E402
from tests.conftest import free_port, wait_for  # noqa: E402
from tests.sonar.sonar_helpers import CAPTURE  # noqa: E402


@pytest.fixture
def emu():  # type: ignore[no-untyped-def]
    e = Sonar3D15Emulator(RecordingSource(CAPTURE), http_port=0, multicast_port=free_port()).start()
    yield e
    e.stop()


def cfg_for(emu: Sonar3D15Emulator, **kw: object) -> SonarConfig:
    h, p = emu.http_address
    base = dict(
        host=h,
        http_port=p,
        udp_mode="unicast",
        iface_ip="127.0.0.1",
        udp_port=free_port(),
        http_backoff_s=0.05,
        http_backoff_max_s=0.2,
        http_timeout_s=2.0,
    )
    base.update(kw)
    return SonarConfig(**base)  # type: ignore[arg-type]


def test_bring_up_configures_the_sonar(emu: Sonar3D15Emulator) -> None:
    cfg = cfg_for(emu, range_max_m=10.0, speed_of_sound=1500.0, salinity="salt", mode="high-frequency")
    info = SonarHttp(cfg).bring_up()
    assert info.product_name == "Sonar 3D-15" and info.version_short == "1.7.1"
    assert info.status["api"] == "ok" and info.status["time"].startswith("warning")
    s = emu.state
    assert s.acoustics_enabled and s.udp_mode == "unicast" and s.unicast_ip == "127.0.0.1"
    assert s.unicast_port == cfg.udp_port
    assert (s.settings.range_max_m, s.settings.speed_of_sound, s.settings.salinity, s.settings.mode) == (
        10.0,
        1500.0,
        "salt",
        "high-frequency",
    )
    assert s.requests[-1] == "POST acoustics/enabled"


def test_unreachable_sonar_retries_then_gives_a_clear_error() -> None:
    port = free_port()  # nothing listens here
    cfg = SonarConfig(host="127.0.0.1", http_port=port, http_retries=2, http_backoff_s=0.01, http_timeout_s=1.0)
    retries: list[str] = []
    http = SonarHttp(cfg, on_retry=retries.append)
    with pytest.raises(SonarHttpError) as ei:
        http.bring_up()
    assert str(ei.value) == f"sonar GET about at 127.0.0.1:{port}: unreachable (connection failed)"
    assert len(retries) == 2 and "retry 1/2" in retries[0] and http.failures == 3


def test_5xx_is_retried_with_backoff_and_succeeds(emu: Sonar3D15Emulator) -> None:
    emu.state.faults.fail_next, emu.state.faults.fail_status = 2, 503
    retries: list[str] = []
    info = SonarHttp(cfg_for(emu), on_retry=retries.append).bring_up()
    assert info.version_short == "1.7.1" and len(retries) == 2 and "HTTP 503" in retries[0]
    assert emu.state.acoustics_enabled


def test_4xx_is_not_retried_and_names_the_call(emu: Sonar3D15Emulator) -> None:
    emu.state.faults.path_status["acoustics/range"] = 400
    retries: list[str] = []
    with pytest.raises(SonarHttpError) as ei:
        SonarHttp(cfg_for(emu), on_retry=retries.append).bring_up()
    assert ei.value.status == 400 and not retries
    assert str(ei.value).startswith("sonar POST acoustics/range at 127.0.0.1:")
    assert "HTTP 400" in str(ei.value)


def test_emulator_rejects_bad_bodies_with_400(emu: Sonar3D15Emulator) -> None:
    import requests

    h, p = emu.http_address
    base = f"http://{h}:{p}/api/v1/integration/"
    assert requests.post(base + "acoustics/speed_of_sound", json=5000.0, timeout=5).status_code == 400
    assert requests.post(base + "acoustics/enabled", json="yes", timeout=5).status_code == 400
    assert (
        requests.post(
            base + "udp",
            json={"mode": "unicast", "unicast_destination_ip": "x", "unicast_destination_port": 1},
            timeout=5,
        ).status_code
        == 400
    )
    assert requests.post(base + "about", json={}, timeout=5).status_code == 405
    assert requests.get(base + "nope", timeout=5).status_code == 404
    r = requests.post(base + "acoustics/enabled", json=True, timeout=5)
    assert r.status_code == 204 and r.content == b""


def test_acoustics_refused_is_reported(emu: Sonar3D15Emulator) -> None:
    emu.state.faults.refuse_acoustics = True
    cfg = cfg_for(emu, http_retries=1)
    with pytest.raises(SonarHttpError) as ei:
        SonarHttp(cfg).bring_up()
    assert ei.value.status == 409 and "POST acoustics/enabled" in str(ei.value) and "409" in str(ei.value)
    assert not emu.state.acoustics_enabled


def _health_sub(bus_client, name: str = "sonar_driver"):  # type: ignore[no-untyped-def]
    got: list = []
    b = bus_client()
    b.subscribe(f"{name}/health", lambda _t, m, _r: got.append(m))
    return got


def _run_service(profile, cfg: SonarConfig):  # type: ignore[no-untyped-def]
    from sonar_driver.service import SonarDriver

    prof = msgspec.structs.replace(profile, sonar=cfg)
    svc = SonarDriver(config=prof)
    t = threading.Thread(target=svc.run, daemon=True)
    t.start()
    return svc, t


def test_service_survives_an_unreachable_sonar_and_recovers(profile, bus_client) -> None:  # type: ignore[no-untyped-def]
    port = free_port()
    cfg = SonarConfig(
        host="127.0.0.1",
        http_port=port,
        udp_mode="unicast",
        iface_ip="127.0.0.1",
        udp_port=free_port(),
        http_retries=1,
        http_backoff_s=0.05,
        http_backoff_max_s=0.3,
        http_timeout_s=1.0,
        degraded_after_s=1.0,
    )
    health = _health_sub(bus_client)
    svc, t = _run_service(profile, cfg)
    try:
        h = wait_for(lambda: next((m for m in reversed(health) if m.counters.get("http_bringup_failures")), None), 20)
        assert h is not None, "no health report with an HTTP failure"
        assert h.state == "degraded" and "unreachable" in h.last_error and f"127.0.0.1:{port}" in h.last_error
        assert h.counters["http_configured"] == 0 and t.is_alive()
        # the sonar appears on that port: the service configures it and data flows
        emu = Sonar3D15Emulator(RecordingSource(CAPTURE), http_port=port, multicast_port=free_port()).start()
        try:
            ok = wait_for(
                lambda: next(
                    (m for m in reversed(health) if m.state == "ok" and m.counters.get("range_image", 0) > 0),
                    None,
                ),
                30,
            )
            assert ok is not None, health[-1] if health else "no health"
            assert ok.counters["http_configured"] == 1 and emu.state.acoustics_enabled
            # the sonar reboots (acoustics off at every boot): silence makes the driver configure it again
            with emu.state.lock:
                emu.state.acoustics_enabled = False
            again = wait_for(lambda: next((m for m in reversed(health) if m.counters.get("http_rebringups")), None), 30)
            assert again is not None and wait_for(lambda: emu.state.acoustics_enabled, 20)
        finally:
            svc.stop()
            t.join(15)
            emu.stop()
        assert not emu.state.acoustics_enabled  # disabled again on stop
    finally:
        svc.stop()
        t.join(15)


def test_service_reports_acoustics_refused(profile, bus_client, emu: Sonar3D15Emulator) -> None:  # type: ignore[no-untyped-def]
    emu.state.faults.refuse_acoustics = True
    health = _health_sub(bus_client)
    svc, t = _run_service(profile, cfg_for(emu, http_retries=1, degraded_after_s=1.0))
    try:
        h = wait_for(lambda: next((m for m in reversed(health) if "409" in m.last_error), None), 20)
        assert h is not None and h.state == "degraded" and "POST acoustics/enabled" in h.last_error
        assert t.is_alive() and h.counters.get("http_retries", 0) >= 1
        emu.state.faults.refuse_acoustics = False  # cooled down: the next bring-up attempt succeeds
        ok = wait_for(lambda: next((m for m in reversed(health) if m.counters.get("http_configured")), None), 20)
        assert ok is not None and emu.state.acoustics_enabled
    finally:
        svc.stop()
        t.join(15)
    assert not t.is_alive()


def test_synchronous_a_request_whose_datagrams_never_come_is_answered_and_counted(  # type: ignore[no-untyped-def]
    profile, bus_client, monkeypatch
) -> None:
    """The sonar's UDP path inside the simulator's frame barrier: loopback UDP drops under extreme load, and a
    driver that waited for datagrams that never come would hold the simulator for ever. A pre-frame request
    that says 3 datagrams were sent, none of which arrive, is answered after the wait (SYNC_WAIT_S), with the
    datagrams the driver did receive (0), and the 3 are counted as lost; the same request again gets the same
    answer, not a second wait."""
    from bus import messages
    from sonar_driver import service as svc_mod

    monkeypatch.setattr(svc_mod, "SYNC_WAIT_S", 0.5)
    cfg = SonarConfig(host="127.0.0.1", http_port=free_port(), udp_mode="unicast", iface_ip="127.0.0.1",
                      udp_port=free_port(), http_retries=1, http_backoff_s=0.05, http_timeout_s=0.5, sync=True)
    answers: list = []
    b = bus_client()
    b.subscribe("sim/sync", lambda _t, m, _r: answers.append(m) if m.phase == "sonar" else None)
    health = _health_sub(bus_client)
    svc, t = _run_service(profile, cfg)
    try:
        assert wait_for(lambda: health, 20)  # up and on the bus
        req = messages.SyncAck(node="sim_shim", stamp_ns=1_000_000_000, phase="request", sonar_datagrams=3)
        b.publish("sim/sync", req)
        assert wait_for(lambda: answers, 20), "the request was never answered"
        a = answers[0]
        assert a.node == "sonar_driver" and a.stamp_ns == req.stamp_ns and a.sonar_datagrams == 0
        lost = wait_for(lambda: next((m for m in reversed(health) if m.counters.get("sync_datagrams_lost")), None), 20)
        assert lost is not None and lost.counters["sync_datagrams_lost"] == 3
        b.publish("sim/sync", req)  # asked again (the answer crossed it): the same answer at once
        assert wait_for(lambda: len(answers) >= 2, 10) and answers[1] == a
        assert lost.counters["sync_datagrams_lost"] == 3 and t.is_alive()
    finally:
        svc.stop()
        t.join(10)
