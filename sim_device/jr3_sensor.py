"""Physics and electronics of the JR3 six-axis force/torque sensor (its CAN protocol lives elsewhere).

Signal chain, per axis, in JR3 counts (+-16384 = full scale):

1. the true wrench at the sensor (tool frame, SI) is scaled to counts with the integer full scales
   the sensor reports (forces in N, moments in 0.1 N m, the jr3-mbed firmware's convention:
   ``N = counts * fs / 16384`` and ``N m = counts * fs / (16384 * 10)``);
2. a cross-coupling matrix ``I + E`` (off-diagonal ``|E_ij|`` in 0.5..1 %, signs and sizes drawn
   from the seed) acts in that normalised space: the residual of an imperfect calibration;
3. an initial offset plus a slow drift (a per-axis ramp plus a small random walk) is added;
4. white noise and quantisation to the rated resolution (11.8 oz force, 1.5 in-lbf moment): the
   white noise has ``sigma = res * sqrt(11/12)`` and the quantiser's step is ``res``, so the total
   standard deviation of the raw (unfiltered) output is the rated resolution itself;
5. the transducer saturates at the rating: raw counts clip at +-16384 and the axis' saturation
   flag latches until the next :meth:`Jr3SensorModel.read`;
6. outputs: the jr3-mbed firmware's first-order IIR (``alpha = Ts / (Ts + 1 / (2 pi fc))`` at the
   8 kHz internal rate, fc = 0 is unfiltered) on the offset-corrected raw stream (that is what
   :meth:`read` returns), and the JR3 DSP's cascaded low-pass filters 1..6 (500, 125, 31.25, 7.813,
   1.953, 0.4883 Hz; modelled as first-order sections, each fed by the previous one) for
   :meth:`read_filter`.

The 8 kHz stream is not run sample by sample: each :meth:`update` covers ``N = dt * 8000``
internal samples under a constant input, so a first-order stage advances with the exact pole
``a^N`` and the white noise it integrated over those samples is drawn in one go with its exact
variance ``sigma^2 (1 - a)^2 (1 - a^2N) / (1 - a^2)``. Stages 2..6 of the DSP cascade take the
previous stage's output as a constant input over ``dt``, which is accurate while their cutoff is
well below ``1 / dt`` (their noise is slightly overstated at ``dt`` = 1 ms).

Zero offsets follows the firmware: the current unfiltered (noisy) raw sample becomes the offset.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from titan_driver.errors import ConfigError

LBF = 4.4482216152605
"""1 lbf in N."""
INCH = 0.0254
"""1 in in m."""
FULL_SCALE_COUNTS = 16384
INTERNAL_RATE_HZ = 8000.0
ZERO_SAMPLES = 64
"""Internal samples averaged by zero-offsets."""
DSP_CUTOFFS_HZ = (500.0, 125.0, 31.25, 7.813, 1.953, 0.4883)
"""JR3 DSP filters 1..6."""


@dataclass(frozen=True)
class Jr3Params:
    """Ratings and imperfections of one JR3 (SI units unless stated)."""

    force_rating: tuple[float, float, float] = (1000 * LBF, 1000 * LBF, 4000 * LBF)
    """Fx, Fy, Fz ratings, N (1000, 1000, 4000 lbf)."""
    moment_rating: tuple[float, float, float] = (4000 * LBF * INCH,) * 3
    """Mx, My, Mz ratings, N m (4000 lbf in)."""
    force_resolution: float = 11.8 / 16 * LBF
    """Rated force resolution, N (11.8 oz)."""
    moment_resolution: float = 1.5 * LBF * INCH
    """Rated moment resolution, N m (1.5 in lbf)."""
    cross_coupling: tuple[float, float] = (0.005, 0.01)
    """Range of the off-diagonal coupling magnitudes, fraction of full scale per full scale."""
    initial_offset: float = 0.02
    """Standard deviation of the power-on offset, fraction of full scale."""
    drift_rate: float = 2e-5
    """Standard deviation of the offset ramp, fraction of full scale per second."""
    drift_walk: float = 1e-5
    """Random-walk intensity of the offset, fraction of full scale per sqrt(second)."""

    def __post_init__(self) -> None:
        for key in ("force_rating", "moment_rating"):
            value = getattr(self, key)
            if len(value) != 3 or not all(math.isfinite(v) and v > 0 for v in value):
                raise ConfigError(f"JR3: {key} must be 3 positive numbers, got {value!r}")
        for key in ("force_resolution", "moment_resolution"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"JR3: {key} must be > 0, got {value!r}")
        lo, hi = self.cross_coupling
        if not (0 <= lo <= hi < 0.2):
            raise ConfigError(f"JR3: cross_coupling must be 0 <= lo <= hi < 0.2, got {self.cross_coupling!r}")
        for key in ("initial_offset", "drift_rate", "drift_walk"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"JR3: {key} must be >= 0, got {value!r}")

    def full_scales(self) -> tuple[tuple[int, int, int], tuple[int, int, int]]:
        """Integer full scales as the sensor reports them: forces in N, moments in 0.1 N m."""
        forces = tuple(round(f) for f in self.force_rating)
        moments = tuple(round(m * 10) for m in self.moment_rating)
        for value in forces + moments:
            if not 0 < value <= 0xFFFF:
                raise ConfigError(f"JR3: full scale {value} does not fit an unsigned 16-bit field")
        return forces, moments  # type: ignore[return-value]


@dataclass(frozen=True)
class Jr3Reading:
    """One acquisition: what the firmware would put in its force and moment frames."""

    counts: tuple[int, int, int, int, int, int]
    """Fx, Fy, Fz, Mx, My, Mz in counts (+-16384 = full scale)."""
    saturated: tuple[bool, bool, bool, bool, bool, bool]
    """Per axis: the transducer hit its rating since the previous read."""
    counter: int
    """16-bit frame counter, incremented by every read."""


def _rint(x: float) -> float:
    """``np.rint`` of a Python float: the nearest integer, halves to even, a zero keeping the sign of ``x``."""
    if not math.isfinite(x):
        return x
    r = float(round(x))
    return r if r else math.copysign(0.0, x)


def _white_gain(a: np.ndarray | float, n: float) -> np.ndarray | float:
    """Std of the state of x+ = a x + (1 - a) e after n steps of unit white e, from zero."""
    return (1.0 - a) * np.sqrt((1.0 - a ** (2.0 * n)) / (1.0 - a * a))


class Jr3SensorModel:
    """A JR3 on the wrist: counts, full scales, resolution floor, drift, coupling, saturation, filters."""

    def __init__(self, params: Jr3Params | None = None, seed: int = 0) -> None:
        self.params = params or Jr3Params()
        p = self.params
        self._rng = np.random.default_rng(seed)
        fs_f, fs_m = p.full_scales()
        # SI per count; inverse gives counts per SI unit.
        self._unit = np.array([f / FULL_SCALE_COUNTS for f in fs_f] + [m / (FULL_SCALE_COUNTS * 10) for m in fs_m])
        res = np.array([p.force_resolution] * 3 + [p.moment_resolution] * 3)
        self._res_counts = res / self._unit
        self._sigma = self._res_counts * math.sqrt(11.0 / 12.0)
        self._res_counts_list, self._sigma_list = self._res_counts.tolist(), self._sigma.tolist()
        lo, hi = p.cross_coupling
        mag = self._rng.uniform(lo, hi, size=(6, 6))
        sign = self._rng.choice((-1.0, 1.0), size=(6, 6))
        self.coupling = np.eye(6) + (mag * sign) * (1.0 - np.eye(6))
        """Cross-coupling matrix in the normalised (counts) space."""
        # The per-axis state is kept in Python floats: :meth:`update` runs at every JR3 update (each SYNC at
        # 1 kHz) and numpy's call overhead on 6-vectors was most of its cost.
        self._offset: list[float] = self._rng.normal(0.0, p.initial_offset * FULL_SCALE_COUNTS, 6).tolist()
        self._ramp: list[float] = self._rng.normal(0.0, p.drift_rate * FULL_SCALE_COUNTS, 6).tolist()
        self._walk = p.drift_walk * FULL_SCALE_COUNTS
        self._zero = [0.0] * 6
        self._raw = [0.0] * 6
        self._clean = [0.0] * 6
        self._dsp = np.zeros((len(DSP_CUTOFFS_HZ), 6))
        self._dsp_a = np.exp(-2.0 * math.pi * np.array(DSP_CUTOFFS_HZ) / INTERNAL_RATE_HZ)
        self._iir = [0.0] * 6
        self._inv_unit = 1.0 / self._unit
        self._coef_key: tuple[float, float] | None = None
        self._coef: tuple = ()
        self._alpha = 1.0
        self.cutoff_hz = 0.0
        self._sat = [False] * 6
        self._counter = 0
        self.time = 0.0

    def full_scales(self) -> tuple[tuple[int, int, int], tuple[int, int, int]]:
        """(force full scales in N, moment full scales in 0.1 N m), as unsigned 16-bit integers."""
        return self.params.full_scales()

    def counts_per_unit(self) -> np.ndarray:
        """Counts per N (forces) and per N m (moments), per axis."""
        return 1.0 / self._unit

    def set_cutoff(self, hz: float) -> None:
        """Set the firmware IIR's cutoff, Hz; 0 turns it off (unfiltered)."""
        if not (math.isfinite(hz) and 0 <= hz <= INTERNAL_RATE_HZ / 2):
            raise ConfigError(f"JR3: cutoff must be in [0, {INTERNAL_RATE_HZ / 2:g}] Hz, got {hz!r}")
        ts = 1.0 / INTERNAL_RATE_HZ
        self.cutoff_hz = float(hz)
        self._alpha = 1.0 if hz == 0 else ts / (ts + 1.0 / (2.0 * math.pi * hz))

    def zero_offsets(self) -> None:
        """Take the present signal, averaged over ZERO_SAMPLES internal samples, as the offset.

        A single raw sample would carry one rated resolution of noise into every later reading;
        an average of 64 samples (8 ms) leaves an eighth of it. The firmware's IIR keeps its state,
        so a filtered output settles to the new zero with the filter's own time constant.
        """
        noise = self._sigma / math.sqrt(ZERO_SAMPLES) * self._rng.standard_normal(6)
        self._zero = np.add(self._clean, noise).tolist()

    def _coefficients(self, dt: float) -> tuple:
        """Per-update constants for a given dt and cutoff (cached: dt rarely changes)."""
        key = (dt, self._alpha)
        if key != self._coef_key:
            n = dt * INTERNAL_RATE_HZ
            a_iir = 1.0 - self._alpha
            an = self._dsp_a**n
            # Stage k takes stage k-1's new output as a constant input: L y+ = diag(a^n) y + e0 x.
            lower = np.eye(len(an)) - np.diag(1.0 - an[1:], -1)
            linv = np.linalg.inv(lower)
            g_iir = float(_white_gain(a_iir, n)) if self._alpha < 1.0 else 0.0
            g_dsp = float(_white_gain(self._dsp_a[0], n))
            res = self._res_counts_list
            self._coef = (
                a_iir**n,
                g_iir,
                linv @ np.diag(an),
                linv[:, :1].copy(),
                1.0 - an[0],
                g_dsp,
                math.sqrt(dt),
                [g_iir * r for r in res],  # per axis: the noise gains times the resolution
                [g_dsp * r for r in res],
            )
            self._coef_key = key
        return self._coef

    def update(self, dt: float, wrench_tool_true: Sequence[float]) -> None:
        """Advance the sensor by ``dt`` seconds under the true wrench at the sensor (tool frame, SI).

        Element-wise on Python floats, the matrix products in numpy: the same IEEE operations in the same order as
        the array expressions in the comments, so the same numbers to the bit.
        """
        if not (dt > 0 and math.isfinite(dt)):
            raise ConfigError(f"JR3: update dt must be > 0, got {dt!r}")
        w = np.asarray(wrench_tool_true, dtype=float)
        if w.shape != (6,) or not math.isfinite(sum(w.tolist())):
            raise ConfigError(f"JR3: wrench must be 6 finite numbers, got {wrench_tool_true!r}")
        an_iir, g_iir, dsp_m, dsp_col, dsp_b, _g_dsp, sqrt_dt, iir_noise, dsp_noise = self._coefficients(dt)
        e = self._rng.standard_normal(24).tolist()
        self.time += dt
        coupled = (self.coupling @ (w * self._inv_unit)).tolist()
        walk = self._walk * sqrt_dt
        keep = 1.0 - an_iir
        filtered = g_iir != 0.0
        fs = float(FULL_SCALE_COUNTS)
        sat = self._sat
        offset, raw, clean, iir, stage_in = [], [], [], [], []
        # One pass over the axes (each on its own; one loop costs less than one per line):
        for i, (o, ramp, c, sigma, res, y, z, g_iir_res, g_dsp_res) in enumerate(
            zip(
                self._offset,
                self._ramp,
                coupled,
                self._sigma_list,
                self._res_counts_list,
                self._iir,
                self._zero,
                iir_noise,
                dsp_noise,
                strict=True,
            )
        ):
            o = o + (ramp * dt + walk * e[i])  # offset += ramp * dt + (walk * sqrt(dt)) * e[0:6]
            sg = c + o  # signal = coupling @ (w / unit) + offset
            # The raw sample at the end of the interval: noise, quantisation, then the transducer's range:
            # raw = rint((signal + sigma * e[6:12]) / res) * res, saturated where |raw| or |signal| > fs, clipped
            # (min(max(x, -fs), fs) written out: two builtin calls cost more than the comparisons).
            r = _rint((sg + sigma * e[6 + i]) / res) * res
            if abs(r) > fs or abs(sg) > fs:
                sat[i] = True
            r = -fs if r < -fs else r
            r = fs if r > fs else r
            cl = -fs if sg < -fs else sg
            cl = fs if cl > fs else cl
            # Noise + quantisation act as white noise of variance res^2 on the filtered paths:
            # iir = an_iir * iir + (1 - an_iir) * (clean - zero) + (g_iir * res) * e[12:18], or raw - zero unfiltered.
            y = an_iir * y + keep * (cl - z) + g_iir_res * e[12 + i] if filtered else r - z
            offset.append(o)
            raw.append(r)
            clean.append(cl)
            iir.append(y)
            stage_in.append(dsp_b * cl + g_dsp_res * e[18 + i])  # dsp_b * clean + (g_dsp * res) * e[18:24]
        self._offset, self._raw, self._clean, self._iir = offset, raw, clean, iir
        # dsp = dsp_m @ dsp + dsp_col * (dsp_b * clean + (g_dsp * res) * e[18:24])
        self._dsp = dsp_m @ self._dsp + dsp_col * np.array(stage_in)

    def peek(self) -> Jr3Reading:
        """What :meth:`read` would return now, changing nothing (the simulator prepares a SYNC's answer with it).

        It changes only when the model is updated (``time`` moves) or read (``counter`` moves)."""
        fs = FULL_SCALE_COUNTS
        # round() is numpy's rint (halves to even) on Python floats: read at every SYNC, numpy costs 4x more here
        counts = tuple([-fs if c < -fs else fs if c > fs else c for c in map(round, self._iir)])  # min(max(c, -fs), fs)
        return Jr3Reading(counts, tuple(self._sat), (self._counter + 1) & 0xFFFF)  # type: ignore[arg-type]

    def take(self, reading: Jr3Reading) -> None:
        """``reading`` (of :meth:`peek`) went out: the saturation latch clears, the frame counter moves to it."""
        self._sat = [False] * 6
        self._counter = reading.counter

    def read(self) -> Jr3Reading:
        """The firmware's output: offset-corrected, IIR-filtered counts; clears the saturation latch."""
        reading = self.peek()
        self.take(reading)
        return reading

    @property
    def counter(self) -> int:
        """The 16-bit frame counter of the last reading taken."""
        return self._counter

    def read_filter(self, index: int) -> tuple[int, ...]:
        """The JR3 DSP's filter ``index`` (0 raw, 1..6 the low-pass cascade), counts, offsets not removed."""
        if index == 0:
            values = self._raw
        elif 1 <= index <= len(DSP_CUTOFFS_HZ):
            values = self._dsp[index - 1]
        else:
            raise ConfigError(f"JR3: filter index must be 0..{len(DSP_CUTOFFS_HZ)}, got {index!r}")
        return tuple(int(c) for c in np.clip(np.rint(values), -FULL_SCALE_COUNTS, FULL_SCALE_COUNTS))

    def to_si(self, counts: Sequence[int]) -> np.ndarray:
        """Counts to N and N m with the reported integer full scales (what a host computes)."""
        return np.asarray(counts, dtype=float) * self._unit
