"""Pose EKF on a simulated trajectory with noise: convergence bounds, outlier gating, missing inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vehicle.config import EkfConfig
from vehicle.ekf import PoseEkf

S = 10**9


def _truth(t: float) -> tuple[np.ndarray, np.ndarray, float]:
    """A lawnmower-ish path: 0.3 m/s forward while slowly turning, diving to 2 m."""
    yaw = 0.1 * t
    p = np.array([3.0 * math.sin(0.1 * t), 3.0 * (1 - math.cos(0.1 * t)), 2.0 * (1 - math.exp(-t / 20))])
    v = np.array([0.3 * math.cos(0.1 * t), 0.3 * math.sin(0.1 * t), 0.1 * math.exp(-t / 20)])
    return p, v, yaw


def _run(
    ekf: PoseEkf,
    seconds: float,
    rng: np.random.Generator,
    outliers: bool = False,
    depth_until: float | None = None,
    position: bool = True,
) -> list[float]:
    errs = []
    for k in range(int(seconds * 20)):  # 20 Hz attitude, 5 Hz depth and DVL, 2 Hz position
        t = k / 20
        t_ns = 10 * S + int(t * S)
        p, v, yaw = _truth(t)
        ekf.update_attitude(t_ns, 0.0, 0.0, yaw + rng.normal(0, 0.02))
        if k % 4 == 0 and (depth_until is None or t < depth_until):
            z = p[2] + rng.normal(0, 0.03)
            if outliers and k % 40 == 0:
                z += 5.0
            ekf.update_depth(t_ns, z)
        if k % 4 == 2:
            c, s = math.cos(yaw), math.sin(yaw)
            vb = (
                c * v[0] + s * v[1] + rng.normal(0, 0.02),
                -s * v[0] + c * v[1] + rng.normal(0, 0.02),
                v[2] + rng.normal(0, 0.02),
            )
            if outliers and k % 40 == 2:
                vb = (vb[0] + 3.0, vb[1] - 3.0, vb[2])
            ekf.update_dvl(t_ns, vb)
        if position and k % 10 == 5:
            n, e = p[0] + rng.normal(0, 0.1), p[1] + rng.normal(0, 0.1)
            if outliers and k % 100 == 55:
                n += 10.0
            ekf.update_position(t_ns, n, e)
        if t > 10:
            st = ekf.state(t_ns)
            errs.append(float(np.linalg.norm(np.array(st.position) - p)))
    return errs


def test_converges_within_bounds_on_a_noisy_trajectory():
    ekf = PoseEkf(EkfConfig())
    errs = _run(ekf, 60, np.random.default_rng(1))
    assert max(errs) < 0.3 and float(np.mean(errs)) < 0.12
    st = ekf.state(10 * S + 60 * S)
    p, v, yaw = _truth(60)
    assert st.valid, st.reason
    assert np.linalg.norm(np.array(st.velocity) - v) < 0.1
    assert abs((st.yaw - yaw + math.pi) % (2 * math.pi) - math.pi) < 0.05
    cov = np.array(st.covariance).reshape(7, 7)
    assert np.allclose(cov, cov.T) and np.all(np.linalg.eigvalsh(cov) > 0)
    assert sum(ekf.rejected.values()) <= 3  # the gate at 0.999 almost never fires on clean data


def test_outliers_are_rejected_and_counted_and_do_not_pull_the_estimate():
    ekf = PoseEkf(EkfConfig())
    errs = _run(ekf, 60, np.random.default_rng(2), outliers=True)
    assert ekf.rejected.get("depth", 0) >= 25  # one in ten depth samples was 5 m off
    assert ekf.rejected.get("dvl", 0) >= 25
    assert ekf.rejected.get("position", 0) >= 5
    assert max(errs) < 0.35


def test_missing_depth_longer_than_timeout_marks_the_pose_invalid():
    cfg = EkfConfig(depth_timeout_s=1.0)
    ekf = PoseEkf(cfg)
    _run(ekf, 30, np.random.default_rng(3), depth_until=20.0)
    st = ekf.state(10 * S + 30 * S)
    assert not st.valid and st.reason == "no depth"
    ekf2 = PoseEkf(cfg)
    _run(ekf2, 30, np.random.default_rng(3))
    assert ekf2.state(10 * S + 30 * S).valid


def test_dead_reckoning_without_position_goes_invalid_when_uncertain():
    ekf = PoseEkf(EkfConfig(max_position_std_m=0.5))
    ekf.update_position(10 * S, 0.0, 0.0)
    ekf.update_depth(10 * S, 1.0)
    for k in range(1, 400):  # 40 s of attitude and depth only: no velocity or position aiding
        t = 10 * S + k * S // 10
        ekf.update_attitude(t, 0, 0, 0.0)
        if k % 2 == 0:
            ekf.update_depth(t, 1.0)
    st = ekf.state(10 * S + 40 * S)
    assert not st.valid and st.reason.startswith("horizontal uncertainty")


def test_nothing_yet_is_invalid_and_non_finite_inputs_are_ignored():
    ekf = PoseEkf(EkfConfig())
    assert not ekf.state(S).valid
    assert not ekf.update_depth(S, math.nan)
    assert not ekf.update_attitude(S, 0, 0, math.inf)
    assert not ekf.update_dvl(S, (math.nan, 0, 0))
    assert all(math.isfinite(v) for v in ekf.state(2 * S).position)


def test_a_wrong_first_position_is_recovered_from_by_re_initialising():
    ekf = PoseEkf(EkfConfig(divergence_rejects=5))
    ekf.update_attitude(S, 0, 0, 0.0)
    ekf.update_depth(S, 1.0)
    ekf.update_position(S, 50.0, 50.0)  # a bad first fix
    for k in range(1, 40):
        t = S + k * S // 2
        ekf.update_attitude(t, 0, 0, 0.0)
        ekf.update_depth(t, 1.0)
        ekf.update_dvl(t, (0.0, 0.0, 0.0))
        ekf.update_position(t, 0.0, 0.0)
    st = ekf.state(S + 20 * S)
    assert ekf.resets >= 1 and math.hypot(*st.position[:2]) < 0.3


def test_a_turning_vehicle_keeps_its_yaw_with_the_gyro_rate() -> None:
    """Turning at the mission's 0.6 rad/s with attitude at 10 Hz: with ATTITUDE's yaw rate driving the
    prediction no fix is rejected and the yaw follows; without it the innovations fail the gate (the yaw
    lagged and the mission drove in circles in the closed loop)."""
    from bus.frames import wrap_angle

    rate = 0.6

    def run(with_rate: bool) -> tuple[int, float]:
        ekf = PoseEkf(EkfConfig())
        worst = 0.0
        for k in range(300):
            t = 10 * S + k * S // 10
            yaw = wrap_angle(rate * k / 10)
            ekf.update_attitude(t, 0.0, 0.0, yaw, rate if with_rate else None)
            if k > 5:
                worst = max(worst, abs(wrap_angle(float(ekf.kf.x[6, 0]) - yaw)))
        return ekf.rejected.get("yaw", 0), worst

    rejected, worst = run(with_rate=True)
    assert rejected == 0 and worst < 0.01
    rejected_old, _ = run(with_rate=False)
    assert rejected_old > 100


def test_boot_clock_stamps_a_burst_when_it_was_measured() -> None:
    from vehicle.telemetry import BootClock

    bc = BootClock()
    assert bc.stamp(0, 900) == 0  # before the clock has ticked: not used for the offset
    assert bc.stamp(5_000_000_000, 1000) == 5_000_000_000  # the first message sets the offset
    # three messages measured 100 ms apart but read in one burst 0.3 s late: their own times come back
    assert [bc.stamp(5_400_000_000, ms) for ms in (1100, 1200, 1300)] == [5_100_000_000, 5_200_000_000, 5_300_000_000]
    assert bc.stamp(5_350_000_000, 1400) == 5_350_000_000  # a less delayed message moves the offset earlier
    assert bc.stamp(9_000_000_000, 10) == 9_000_000_000  # boot time went back: a reboot, learnt afresh


def test_chi2_gates_match_scipy_and_the_prediction_matches_filterpy_bit_for_bit() -> None:
    """The EKF imports neither scipy nor filterpy (start-up CPU, issue #13): its own gates and prediction must
    be theirs. Gates: scipy.stats.chi2.ppf to 1e-13; prediction: filterpy's KalmanFilter.predict exactly."""
    import subprocess
    import sys

    from filterpy.kalman import KalmanFilter
    from scipy.stats import chi2

    from vehicle.ekf import _Filter, chi2_quantile

    for p in [*np.linspace(0.51, 0.99999, 50), 0.9, 0.99, 0.999, 0.9999]:
        for k in (1, 2, 3):
            assert chi2_quantile(float(p), k) == pytest.approx(float(chi2.ppf(float(p), k)), rel=1e-13, abs=0)
    rng = np.random.default_rng(3)
    ours, theirs = _Filter(7), KalmanFilter(dim_x=7, dim_z=1)
    a = rng.normal(size=(7, 7))
    x0 = rng.normal(size=(7, 1))
    ours.P, theirs.P = a @ a.T, a @ a.T
    ours.x, theirs.x = x0.copy(), x0.copy()
    for _ in range(200):
        F = np.eye(7)
        F[0, 3] = F[1, 4] = F[2, 5] = rng.uniform(0.001, 1.0)
        Q = np.diag(rng.uniform(0, 0.1, 7))
        ours.predict(F=F, Q=Q)
        theirs.predict(F=F, Q=Q)
        assert np.array_equal(ours.x, theirs.x) and np.array_equal(ours.P, theirs.P)
    code = "import sys, vehicle.ekf; print(sorted(m for m in ('scipy', 'filterpy') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
