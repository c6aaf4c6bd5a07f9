"""Current models: constant, depth profile, tidal ellipse, seeded gusts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from merrow.sim.currents import (
    ConstantCurrentSettings,
    CurrentModel,
    DepthProfileCurrentSettings,
    GustCurrent,
    GustCurrentSettings,
    TidalCurrentSettings,
    current_model,
)

P = np.array([1.0, 2.0, 10.0])


def test_constant_current() -> None:
    model = current_model(ConstantCurrentSettings(velocity=(0.2, -0.1, 0.0)))
    assert isinstance(model, CurrentModel)
    assert np.allclose(model.velocity(0.0, P), [0.2, -0.1, 0.0])
    assert np.allclose(model.velocity(1e4, -P), [0.2, -0.1, 0.0])


def test_depth_profile_interpolates_and_holds() -> None:
    config = DepthProfileCurrentSettings(
        depths=[0.0, 20.0, 40.0], velocities=[(0.4, 0, 0), (0.2, 0.1, 0), (0.0, 0.0, 0)]
    )
    model = current_model(config)
    assert np.allclose(model.velocity(0, [0, 0, 10.0]), [0.3, 0.05, 0])
    assert np.allclose(model.velocity(0, [0, 0, 30.0]), [0.1, 0.05, 0])
    assert np.allclose(model.velocity(0, [0, 0, -5.0]), [0.4, 0, 0])
    assert np.allclose(model.velocity(0, [0, 0, 99.0]), [0, 0, 0])


def test_tidal_current_period_peak_and_ellipse() -> None:
    period = 600.0
    config = TidalCurrentSettings(
        max_speed=0.5, minor_axis_ratio=0.2, direction_deg=30.0, period=period, phase_deg=90.0
    )
    model = current_model(config)
    major = np.array([math.cos(math.radians(30)), math.sin(math.radians(30)), 0.0])
    assert np.allclose(model.velocity(0.0, P), 0.5 * major)  # phase 90 deg starts at peak flood
    for t in (13.0, 250.0, 477.0):
        assert np.allclose(model.velocity(t, P), model.velocity(t + period, P))
    assert np.allclose(model.velocity(period / 2, P), -0.5 * major)  # ebb
    quarter = model.velocity(period / 4, P)
    assert np.linalg.norm(quarter) == pytest.approx(0.1)  # slack along the major axis: minor axis flow
    assert abs(quarter @ major) < 1e-12
    speeds = np.linalg.norm([model.velocity(t, P) for t in np.linspace(0, period, 200)], axis=1)
    assert speeds.max() == pytest.approx(0.5, abs=1e-3) and speeds.min() == pytest.approx(0.1, abs=1e-3)


def gust(seed: int = 3, std: float = 0.2, tau: float = 2.0) -> CurrentModel:
    return current_model(GustCurrentSettings(mean=(0.1, 0.0, 0.0), std=std, time_constant=tau, seed=seed))


def test_gusts_are_deterministic_whatever_the_query_pattern() -> None:
    times = np.linspace(0.0, 400.0, 301)
    forward = np.array([gust().velocity(t, P) for t in times])
    shuffled_model = gust()
    order = np.random.default_rng(0).permutation(times.size)
    shuffled = np.empty_like(forward)
    for i in order:
        shuffled[i] = shuffled_model.velocity(times[i], P)
    assert np.array_equal(forward, shuffled)
    other = np.array([gust(seed=4).velocity(t, P) for t in times])
    assert not np.allclose(forward, other)
    assert np.array_equal(forward, np.array([gust().velocity(t, P) for t in times]))


def test_gust_statistics_match_configuration() -> None:
    std, tau = 0.2, 2.0
    model = gust(std=std, tau=tau)
    dt = 0.1
    v = np.array([model.velocity(t, P) for t in np.arange(0.0, 4000.0 * tau, dt)])
    assert v.mean(axis=0) == pytest.approx([0.1, 0.0, 0.0], abs=0.03)
    assert v[:, :2].std(axis=0) == pytest.approx([std, std], rel=0.1)
    assert v[:, 2].std() == pytest.approx(std / 4, rel=0.1)
    x = v[:, 0] - v[:, 0].mean()
    lag = int(round(tau / dt))
    correlation = float(np.mean(x[:-lag] * x[lag:]) / x.var())
    assert correlation == pytest.approx(math.exp(-1.0), abs=0.06)


def test_gust_rejects_bad_settings() -> None:
    with pytest.raises(ValueError, match="time_constant"):
        GustCurrent([0, 0, 0], 0.1, 0.0, np.random.default_rng(0))
