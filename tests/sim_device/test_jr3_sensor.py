"""JR3 physics model: scaling, full scales, resolution floor, offsets, saturation, coupling, filters."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from sim_device.jr3_sensor import DSP_CUTOFFS_HZ, LBF, Jr3Params, Jr3SensorModel
from titan_driver.errors import ConfigError

DT = 1e-3
FS_F = np.array([1000, 1000, 4000]) * LBF
FS_M = 4000 * LBF * 0.0254


def _reads(sensor: Jr3SensorModel, wrench, n: int) -> np.ndarray:
    out = np.empty((n, 6))
    for i in range(n):
        sensor.update(DT, wrench)
        out[i] = sensor.read().counts
    return out


def _zeroed(seed: int = 1, **params) -> Jr3SensorModel:
    s = Jr3SensorModel(Jr3Params(**params), seed=seed)
    s.update(DT, np.zeros(6))
    s.zero_offsets()
    return s


def test_full_scales_follow_the_ratings_in_firmware_units():
    forces, moments = Jr3SensorModel().full_scales()
    assert forces == (4448, 4448, 17793)  # N: 1000, 1000, 4000 lbf
    assert moments == (4519, 4519, 4519)  # 0.1 N m: 4000 lbf in = 451.9 N m
    assert all(0 < v <= 0xFFFF for v in forces + moments)


def test_counts_scaling_forces_and_moments():
    s = _zeroed(drift_rate=0.0, drift_walk=0.0, cross_coupling=(0.0, 0.0))
    wrench = np.array([500.0, -250.0, 1000.0, 100.0, -40.0, 20.0])
    # Loaded minus unloaded means: the one noisy sample taken as the zero cancels out.
    mean = _reads(s, wrench, 4000)[100:].mean(axis=0) - _reads(s, np.zeros(6), 4000)[100:].mean(axis=0)
    forces, moments = s.full_scales()
    expected = np.concatenate([wrench[:3] * 16384 / np.array(forces), wrench[3:] * 16384 * 10 / np.array(moments)])
    assert mean == pytest.approx(expected, abs=1.0)  # counts (noise of the mean: < 0.3 count)
    # And the host's conversion (N = counts * fs / 16384, N m = counts * fs / 163840) gives SI back.
    si = np.concatenate([mean[:3] * np.array(forces) / 16384, mean[3:] * np.array(moments) / 163840])
    assert si[:3] == pytest.approx(wrench[:3], abs=1.5)
    assert si[3:] == pytest.approx(wrench[3:], abs=0.1)
    # One count of Fx is about 0.061 lbf.
    assert forces[0] / 16384 / LBF == pytest.approx(0.061, abs=0.001)


def test_resolution_floor_is_the_rated_resolution():
    # Stated design: the raw (unfiltered) output's standard deviation is the rated resolution
    # (11.8 oz = 3.28 N, 1.5 in lbf = 0.169 N m), many counts, not one.
    s = _zeroed()
    counts = _reads(s, np.zeros(6), 4000)
    forces, moments = s.full_scales()
    unit = np.concatenate([np.array(forces) / 16384, np.array(moments) / 163840])
    std = (counts * unit).std(axis=0)
    res = np.array([11.8 / 16 * LBF] * 3 + [1.5 * LBF * 0.0254] * 3)
    print("\nJR3 raw noise std / rated resolution:", np.round(std / res, 3))
    assert std == pytest.approx(res, rel=0.1)
    assert np.all(res / unit > 2.5)  # the floor spans several counts


def test_firmware_filter_reduces_noise_and_has_the_right_pole():
    # A noisier sensor (10x the rated floor) so that the output's whole counts do not mask it.
    noisy = {"force_resolution": 33.0, "moment_resolution": 1.7, "drift_rate": 0.0, "drift_walk": 0.0}
    s = _zeroed(**noisy)
    s.set_cutoff(10.0)
    quiet = _reads(s, np.zeros(6), 3000)[500:]
    raw = _zeroed(**noisy)
    loud = _reads(raw, np.zeros(6), 3000)
    # First-order low pass at 10 Hz on 8 kHz white noise: std ratio sqrt(alpha / (2 - alpha)).
    ts = 1 / 8000
    alpha = ts / (ts + 1 / (2 * math.pi * 10))
    # The output's rounding to whole counts adds 1/12 count^2.
    expected = np.sqrt((math.sqrt(alpha / (2 - alpha)) * loud.std(axis=0)) ** 2 + 1 / 12)
    assert quiet.std(axis=0) == pytest.approx(expected, rel=0.2)
    assert np.all(quiet.std(axis=0) < 0.2 * loud.std(axis=0))
    # Step response: 1 - exp(-t / tau) with tau = 1 / (2 pi fc) (exact at the update instants).
    step = np.array([0.0, 0.0, 4000.0, 0.0, 0.0, 0.0])
    s2 = _zeroed(drift_rate=0.0, drift_walk=0.0, cross_coupling=(0.0, 0.0))
    s2.set_cutoff(10.0)
    _reads(s2, np.zeros(6), 500)
    y = _reads(s2, step, 100)[:, 2] / (4000 * 16384 / 17793)
    t = np.arange(1, 101) * DT
    tau_d = -math.log(1 - alpha) * 8000  # discrete pole per second
    assert y == pytest.approx(1 - np.exp(-t * tau_d), abs=0.02)
    assert 1 / tau_d == pytest.approx(1 / (2 * math.pi * 10), rel=0.05)


def test_dsp_filters_cascade_and_cutoffs():
    assert DSP_CUTOFFS_HZ == (500.0, 125.0, 31.25, 7.813, 1.953, 0.4883)
    s = Jr3SensorModel(Jr3Params(drift_rate=0.0, drift_walk=0.0, initial_offset=0.0), seed=4)
    _reads(s, np.zeros(6), 10)
    times = {}
    y_prev = None
    for i in range(1, 3001):
        s.update(DT, np.array([0.0, 0.0, 8000.0, 0, 0, 0]))
        for k in (4, 6):
            v = s.read_filter(k)[2] / (8000 * 16384 / 17793)
            if k not in times and v > 1 - math.exp(-1):
                times[k] = i * DT
        y_prev = s.read_filter(1)[2]
    # 63 % time of a cascade is about the sum of its time constants.
    for k in (4, 6):
        expected = sum(1 / (2 * math.pi * f) for f in DSP_CUTOFFS_HZ[:k])
        assert times[k] == pytest.approx(expected, rel=0.15)
    assert y_prev == pytest.approx(8000 * 16384 / 17793, abs=15)


def test_offset_present_at_power_on_and_removed_by_zero_offsets():
    s = Jr3SensorModel(seed=7)
    before = _reads(s, np.zeros(6), 500).mean(axis=0)
    # Power-on offsets: 2 % of full scale (about 330 counts) standard deviation per axis.
    assert np.abs(before).max() > 100
    s.zero_offsets()
    after = _reads(s, np.zeros(6), 2000).mean(axis=0)
    res_counts = np.array([12.1, 12.1, 3.0, 6.1, 6.1, 6.1])
    # Left: the one noisy sample the firmware takes as the zero (std = resolution) plus 2 s of drift.
    assert np.all(np.abs(after) < 4 * res_counts + 3)
    assert np.abs(after).max() < np.abs(before).max() / 10


def test_offset_drifts_slowly():
    s = _zeroed(seed=2, drift_rate=1e-3, drift_walk=0.0)  # exaggerated ramp: 16 counts/s per sigma
    s.set_cutoff(1.0)
    start = _reads(s, np.zeros(6), 3000)[-500:].mean(axis=0)
    end = _reads(s, np.zeros(6), 10000)[-500:].mean(axis=0)
    drift = (end - start) / 10.0
    ramp = s._ramp  # counts/s drawn from the seed
    assert drift == pytest.approx(ramp, abs=1.5)


def test_saturation_flags_at_the_ratings_and_latch_until_read():
    s = _zeroed(cross_coupling=(0.0, 0.0))
    s.update(DT, np.array([0.9 * FS_F[0], 0, 0, 0, 0, 0]))
    r = s.read()
    assert r.saturated == (False,) * 6
    s.update(DT, np.array([1.05 * FS_F[0], 0, -1.2 * FS_F[2], 0, 0, 1.1 * FS_M]))
    s.update(DT, np.zeros(6))  # back in range: the flags stay latched until the next read
    r = s.read()
    assert r.saturated == (True, False, True, False, False, True)
    assert s.read().saturated == (False,) * 6
    s.update(DT, np.array([2.0 * FS_F[0], 0, 0, 0, 0, 0]))
    counts = s.read().counts
    assert 16384 - 30 <= counts[0] <= 16384  # clipped at full scale (minus the zero taken at rest)
    assert all(abs(c) <= 16384 for c in counts)


def test_cross_coupling_is_small_but_not_zero():
    s = _zeroed(seed=11, drift_rate=0.0, drift_walk=0.0)
    off = s.coupling - np.eye(6)
    mags = np.abs(off[~np.eye(6, dtype=bool)])
    assert np.all(mags >= 0.005) and np.all(mags <= 0.01)
    # A pure Fz shows up on the other axes, by that much, in counts.
    fz = 10000.0
    mean = _reads(s, np.array([0, 0, fz, 0, 0, 0]), 3000)[100:].mean(axis=0)
    fz_counts = fz * 16384 / 17793
    others = np.delete(mean, 2) / fz_counts
    assert np.all(np.abs(others) > 0.003)
    assert np.all(np.abs(others) < 0.012)
    assert others == pytest.approx(np.delete(off[:, 2], 2), abs=0.002)


def test_deterministic_per_seed():
    a = _reads(Jr3SensorModel(seed=5), np.ones(6) * 10, 50)
    b = _reads(Jr3SensorModel(seed=5), np.ones(6) * 10, 50)
    c = _reads(Jr3SensorModel(seed=6), np.ones(6) * 10, 50)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.array_equal(Jr3SensorModel(seed=5).coupling, Jr3SensorModel(seed=5).coupling)


def test_frame_counter_is_16_bit():
    s = Jr3SensorModel()
    counters = [s.read().counter for _ in range(70000)]
    assert counters[0] == 1
    assert max(counters) == 0xFFFF
    assert counters[65535] == 0  # wrapped
    assert all((b - a) & 0xFFFF == 1 for a, b in itertools.pairwise(counters))


def test_bad_input_is_named():
    s = Jr3SensorModel()
    with pytest.raises(ConfigError, match="cutoff"):
        s.set_cutoff(-1.0)
    with pytest.raises(ConfigError, match="wrench"):
        s.update(DT, [1.0, 2.0])
    with pytest.raises(ConfigError, match="dt"):
        s.update(0.0, np.zeros(6))
    with pytest.raises(ConfigError, match="filter index"):
        s.read_filter(7)


def test_a_reading_rounds_halves_to_even_and_stops_at_full_scale_as_the_firmware_counts() -> None:
    """read() on Python floats gives what np.rint and np.clip give: halves to even, +-16384 at most."""
    from sim_device.jr3_sensor import FULL_SCALE_COUNTS as FS

    s = Jr3SensorModel()
    for filtered in ([0.5, 1.5, -0.5, -2.5, 2.4999, -7.6], [FS + 0.4, -FS - 3.0, FS - 0.5, 1e9, -1e9, 0.0]):
        s._iir = np.array(filtered)
        expected = np.clip(np.rint(np.array(filtered)), -FS, FS).astype(int).tolist()
        reading = s.read()
        assert list(reading.counts) == expected
        assert all(type(c) is int for c in reading.counts)
    assert list(s.read().counts) == [FS, -FS, FS, FS, -FS, 0]  # FS - 0.5 rounds to the even FS
