"""Metrics on signals with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from susp_gym.metrics import Trajectory, aggregate, episode_metrics


def make_traj(n=1000, dt=0.01, **overrides):
    t = dt * np.arange(1, n + 1)
    fields = dict(
        dt=dt,
        state=np.zeros((n, 4)),
        estimate=np.zeros((n, 4)),
        road=np.zeros(n),
        body_acc=np.zeros(n),
        force=np.zeros(n),
        rsd=np.zeros(n),
        rtf=np.zeros(n),
        reward=np.ones(n),
    )
    fields.update(overrides)
    return Trajectory(**fields), t


def test_sine_peak_and_rms():
    n = 1000
    t = 0.01 * np.arange(1, n + 1)
    acc = 2.0 * np.sin(2 * np.pi * 1.0 * t)  # whole periods: RMS = A / sqrt(2)
    traj, _ = make_traj(n, body_acc=acc, rtf=-0.5 * np.ones(n), rsd=0.25 * np.sin(2 * np.pi * t))
    m = episode_metrics(traj)
    assert m["peak_acc"] == pytest.approx(2.0, rel=1e-3)
    assert m["rms_acc"] == pytest.approx(2.0 / np.sqrt(2), rel=1e-9)
    assert m["peak_rtf"] == 0.5 and m["rms_rtf"] == 0.5
    assert m["peak_rsd"] == pytest.approx(0.25, rel=1e-3)
    assert m["steps"] == n and m["duration"] == pytest.approx(10.0)
    assert m["return"] == pytest.approx(n)


def test_estimation_errors_per_state():
    n = 400
    state = np.zeros((n, 4))
    est = np.zeros((n, 4))
    est[:, 1] = 0.1  # constant error on z_s'
    est[::2, 3] = 1.0  # error 1 on half the samples of z_u'
    traj, _ = make_traj(n, state=state, estimate=est)
    m = episode_metrics(traj)
    assert m["rms_err_z_s_dot"] == pytest.approx(0.1) and m["peak_err_z_s_dot"] == pytest.approx(0.1)
    assert m["rms_err_z_u_dot"] == pytest.approx(np.sqrt(0.5)) and m["peak_err_z_u_dot"] == 1.0
    assert m["rms_err_z_s"] == 0.0


def test_aggregate_mean_std_and_failure_rate():
    rows = [{"rms_acc": 1.0, "failed": False}, {"rms_acc": 3.0, "failed": True}]
    agg = aggregate(rows)
    assert agg["rms_acc"] == 2.0
    assert agg["rms_acc_std"] == pytest.approx(np.sqrt(2.0))
    assert agg["failure_rate"] == 0.5 and agg["episodes"] == 2
    with pytest.raises(ValueError):
        aggregate([])


def test_aggregate_keeps_the_worst_episodes_peak():
    rows = [{"peak_rsd": 0.4, "rms_acc": 1.0, "failed": False}, {"peak_rsd": 1.2, "rms_acc": 3.0, "failed": False}]
    agg = aggregate(rows)
    assert agg["peak_rsd"] == pytest.approx(0.8) and agg["max_peak_rsd"] == 1.2  # the mean hides the 2nd's limit
    assert "max_rms_acc" not in agg


def test_rms_of_a_diverged_record_is_finite_without_warnings():
    import warnings

    from susp_gym.comfort import rms as _rms

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert _rms(np.array([1e300, -1e300, 0.0])) == pytest.approx(1e300 * np.sqrt(2 / 3))
    assert _rms(np.array([3.0, 4.0])) == pytest.approx(np.sqrt(12.5))


def test_rms_jerk_of_a_sine_is_omega_times_the_rms_acceleration():
    # 1 kHz physics samples of a 2 Hz sine over whole periods: jerk RMS = omega * acc RMS, to the
    # finite difference's error (sinc(omega h / 2): 7e-5 here) and one difference fewer than samples.
    from susp_gym.plant import PHYSICS_RECORD

    n_ctrl, n_sub, h = 500, 10, 0.001
    t = h * np.arange(1, n_ctrl * n_sub + 1)
    omega = 2 * np.pi * 2.0
    physics = np.zeros(t.size, dtype=PHYSICS_RECORD)
    physics["body_acc"] = 3.0 * np.sin(omega * t)
    traj, _ = make_traj(n_ctrl, physics=physics, physics_dt=h)
    m = episode_metrics(traj)
    assert m["rms_jerk"] == pytest.approx(omega * m["rms_acc"], rel=5e-4)
    # A control-rate record: the same, at dt.
    acc = 3.0 * np.sin(omega * 0.01 * np.arange(1, 1001))
    m = episode_metrics(make_traj(1000, body_acc=acc)[0])
    assert m["rms_jerk"] == pytest.approx(omega * m["rms_acc"], rel=2e-3)


def test_rms_force_rate_of_a_ramp_is_its_slope():
    n, dt = 300, 0.01
    force = 250.0 + 1200.0 * dt * np.arange(n)  # 1200 N/s
    m = episode_metrics(make_traj(n, dt=dt, force=force)[0])
    assert m["rms_force_rate"] == pytest.approx(1200.0, rel=1e-9)
    assert episode_metrics(make_traj(n, force=np.full(n, 80.0))[0])["rms_force_rate"] == 0.0
    one = episode_metrics(make_traj(1)[0])
    assert np.isnan(one["rms_force_rate"]) and np.isnan(one["rms_jerk"])
