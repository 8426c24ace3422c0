"""Sensor noise: seeded, drawn up front, uniform within +-pp/2 or gaussian with std pp/6; dropouts held."""

from __future__ import annotations

import math

import numpy as np
import pytest

from atls.sim.noise import NoiseSpec, Sensor


def _measure_all(sensor: Sensor, qpos: np.ndarray, qvel: np.ndarray):
    """Measurements for every row of qpos/qvel (copies: the sensor reuses its buffers)."""
    qs, qds = [], []
    for k in range(qpos.shape[0]):
        q, qd = sensor.measure(k, qpos[k], qvel[k])
        qs.append(q.copy())
        qds.append(qd.copy())
    return np.array(qs), np.array(qds)


def _truth(rng, n_samples, n):
    return rng.uniform(-1, 1, (n_samples, n)), rng.uniform(-0.6, 0.6, (n_samples, n))


def test_seeded_reproducibility():
    rng = np.random.default_rng(0)
    qpos, qvel = _truth(rng, 500, 3)
    spec = NoiseSpec("uniform", 0.02, 0.08, seed=7)
    a = _measure_all(Sensor(3, 500, spec), qpos, qvel)
    b = _measure_all(Sensor(3, 500, spec), qpos, qvel)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    c = _measure_all(Sensor(3, 500, NoiseSpec("uniform", 0.02, 0.08, seed=8)), qpos, qvel)
    assert not np.array_equal(a[0], c[0])
    assert not np.array_equal(a[1], c[1])
    # the same spec, gaussian, also reproducible
    g = NoiseSpec("gaussian", 0.02, 0.08, seed=7)
    np.testing.assert_array_equal(_measure_all(Sensor(3, 500, g), qpos, qvel)[0],
                                  _measure_all(Sensor(3, 500, g), qpos, qvel)[0])


def test_noise_is_drawn_up_front():
    """Sample k's noise depends on k only, not on how many or which samples were measured before."""
    spec = NoiseSpec("gaussian", 0.02, 0.08, seed=3)
    s1, s2 = Sensor(2, 100, spec), Sensor(2, 100, spec)
    zero = np.zeros(2)
    for k in range(100):
        s1.measure(k, zero, zero)
    q_a = {k: s1.measure(k, zero, zero)[0].copy() for k in (5, 50, 99)}
    q_b = {k: s2.measure(k, zero, zero)[0].copy() for k in (99, 50, 5)}
    for k in q_a:
        np.testing.assert_array_equal(q_a[k], q_b[k])


def test_uniform_within_half_peak_to_peak():
    n_samples, n = 20000, 3
    rng = np.random.default_rng(1)
    qpos, qvel = _truth(rng, n_samples, n)
    q_pp, qd_pp = 2e-2, 8e-2
    q, qd = _measure_all(Sensor(n, n_samples, NoiseSpec("uniform", q_pp, qd_pp, seed=1)), qpos, qvel)
    for noise, pp in ((q - qpos, q_pp), (qd - qvel, qd_pp)):
        assert np.all(np.abs(noise) <= pp / 2 * (1 + 1e-12))
        span = noise.max(axis=0) - noise.min(axis=0)
        assert np.all(span > 0.998 * pp), span / pp  # the range is close to pp
        assert np.abs(noise.mean(axis=0)).max() < 0.02 * pp
        np.testing.assert_allclose(noise.std(axis=0), pp / math.sqrt(12), rtol=0.02)
        # independent joints and samples
        assert abs(np.corrcoef(noise[:, 0], noise[:, 1])[0, 1]) < 0.03
        assert abs(np.corrcoef(noise[1:, 0], noise[:-1, 0])[0, 1]) < 0.03


def test_gaussian_std_is_sixth_of_peak_to_peak():
    n_samples, n = 40000, 2
    rng = np.random.default_rng(2)
    qpos, qvel = _truth(rng, n_samples, n)
    q_pp, qd_pp = 2e-2, 8e-2
    q, qd = _measure_all(Sensor(n, n_samples, NoiseSpec("gaussian", q_pp, qd_pp, seed=5)), qpos, qvel)
    for noise, pp in ((q - qpos, q_pp), (qd - qvel, qd_pp)):
        np.testing.assert_allclose(noise.std(axis=0), pp / 6, rtol=0.015)
        assert np.abs(noise.mean(axis=0)).max() < 0.02 * pp
        inside = np.mean(np.abs(noise) <= pp / 2)
        assert inside == pytest.approx(0.9973, abs=0.002)  # 3 sigma


def test_zero_amplitude_on_one_signal():
    rng = np.random.default_rng(3)
    qpos, qvel = _truth(rng, 200, 2)
    q, qd = _measure_all(Sensor(2, 200, NoiseSpec("uniform", 0.0, 0.08, seed=1)), qpos, qvel)
    np.testing.assert_array_equal(q, qpos)
    assert np.all(np.abs(qd - qvel) <= 0.04) and not np.array_equal(qd, qvel)


@pytest.mark.parametrize("noise", [None, NoiseSpec("uniform", 0.0, 0.0, seed=1), NoiseSpec("gaussian")])
def test_no_noise_is_an_exact_copy(noise):
    rng = np.random.default_rng(4)
    qpos, qvel = _truth(rng, 300, 4)
    sensor = Sensor(4, 300, noise)
    q, qd = _measure_all(sensor, qpos, qvel)
    np.testing.assert_array_equal(q, qpos)
    np.testing.assert_array_equal(qd, qvel)
    assert sensor.dropouts == 0
    # the measurement is a copy: changing it does not touch the plant's state
    x, xd = qpos[0].copy(), qvel[0].copy()
    mq, mqd = sensor.measure(0, x, xd)
    assert mq is not x and mqd is not xd
    mq += 1.0
    np.testing.assert_array_equal(x, qpos[0])


def test_nan_measurements_replaced_by_last_finite():
    n_samples, n = 5000, 2
    rng = np.random.default_rng(5)
    qpos, qvel = _truth(rng, n_samples, n)
    spec = NoiseSpec("uniform", 0.02, 0.08, seed=9, nan_rate=0.2)
    sensor = Sensor(n, n_samples, spec)
    clean = Sensor(n, n_samples, NoiseSpec("uniform", 0.02, 0.08, seed=9))
    q, qd = _measure_all(sensor, qpos, qvel)
    assert np.all(np.isfinite(q)) and np.all(np.isfinite(qd))
    # a dropout repeats the previous measurement (q and qdot alike)
    repeated = np.all(q[1:] == q[:-1], axis=1) & np.all(qd[1:] == qd[:-1], axis=1)
    n_drop = sensor.dropouts
    assert 0.15 * n_samples < n_drop < 0.25 * n_samples
    first_is_drop = np.array_equal(q[0], np.zeros(n))
    assert repeated.sum() + first_is_drop == n_drop
    # the samples that are not dropouts carry the same noise as without dropouts
    cq, cqd = _measure_all(clean, qpos, qvel)
    ok = np.concatenate([[not first_is_drop], ~repeated])
    np.testing.assert_array_equal(q[ok], cq[ok])
    np.testing.assert_array_equal(qd[ok], cqd[ok])
    # and a dropout holds the last finite one
    last = None
    for k in range(n_samples):
        if ok[k]:
            last = (cq[k], cqd[k])
        elif last is not None:
            np.testing.assert_array_equal(q[k], last[0])
            np.testing.assert_array_equal(qd[k], last[1])


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_state_held_and_counted(bad):
    sensor = Sensor(2, 10, None)
    # before any finite measurement: the zero state
    q, qd = sensor.measure(0, np.array([bad, 0.0]), np.array([0.1, 0.2]))
    np.testing.assert_array_equal(q, [0.0, 0.0])
    np.testing.assert_array_equal(qd, [0.0, 0.0])
    assert sensor.dropouts == 1
    q, qd = sensor.measure(1, np.array([0.3, 0.4]), np.array([0.5, 0.6]))
    np.testing.assert_array_equal(q, [0.3, 0.4])
    q, qd = sensor.measure(2, np.array([0.7, 0.8]), np.array([0.0, bad]))
    np.testing.assert_array_equal(q, [0.3, 0.4])
    np.testing.assert_array_equal(qd, [0.5, 0.6])
    q, qd = sensor.measure(3, np.array([bad, bad]), np.array([bad, bad]))
    np.testing.assert_array_equal(q, [0.3, 0.4])
    np.testing.assert_array_equal(qd, [0.5, 0.6])
    assert sensor.dropouts == 3
    q, qd = sensor.measure(4, np.array([0.9, 1.0]), np.array([1.1, 1.2]))
    np.testing.assert_array_equal(q, [0.9, 1.0])
    np.testing.assert_array_equal(qd, [1.1, 1.2])
    assert sensor.dropouts == 3


def test_unknown_kind_rejected():
    with pytest.raises(ValueError):
        Sensor(2, 10, NoiseSpec("pink", 0.01, 0.01))


def test_spec_as_dict_round_trip():
    spec = NoiseSpec("gaussian", 0.01, 0.02, seed=3, nan_rate=0.1)
    assert NoiseSpec(**spec.as_dict()) == spec
