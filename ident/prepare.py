"""Preparing a free decay: release, tail, equilibrium offset, decimation.

1. The dominant frequency from the spectrum of the detrended angle.
2. The extrema (scipy.signal.find_peaks on the angle and its negative, at
   least 0.6 of a period apart) and the equilibrium offset, the median of the
   midpoints of consecutive maximum/minimum pairs (an encoder's zero is
   rarely the hanging position).
3. The release: the extremum of largest amplitude; the hand motion before it
   is dropped (the pendulum is released at rest at a turning point).
4. The tail: samples after the last extremum whose amplitude exceeds the
   floor (5 counts, or 5 sigma of the noise) are dropped.
5. Decimation: above ``target_rate_hz`` x 2 the uniformly sampled angle is
   low-pass filtered and decimated (scipy.signal.decimate, FIR, zero phase):
   quantisation errors at high rates are correlated from sample to sample,
   and filtering decorrelates and averages them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal

from .io import Recording, RecordingError

__all__ = ["PreparedDecay", "prepare_decay", "extrema"]


@dataclass(frozen=True)
class PreparedDecay:
    """A free decay ready for fitting.

    Attributes
    ----------
    t_s : ndarray, shape (n,)
        Times from the release [s] (t_s[0] = 0).
    theta_rad : ndarray, shape (n,)
        Angle as measured [rad] (offset not removed).
    sigma_rad : ndarray or None
        Per-sample uncertainty [rad], if the recording gave one.
    t0_s : float
        Time of the release in the recording's clock [s].
    offset_rad : float
        First estimate of the equilibrium (hanging) angle [rad].
    freq_hz : float
        Dominant (damped, finite-amplitude) frequency [Hz].
    peak_t_s, peak_amp_rad : ndarray
        Times [s, from the release] and amplitudes |theta - offset| [rad] of
        the extrema used.
    resolution_rad : float or None
        One encoder count [rad], if known.
    noise_rad : float
        First estimate of the measurement noise (standard deviation) [rad].
    decimation : int
        Factor applied (1 for none).
    source : str
    dropped_before_s, dropped_after_s : float
        Durations removed before the release and in the tail [s].
    """

    t_s: np.ndarray
    theta_rad: np.ndarray
    sigma_rad: np.ndarray | None
    t0_s: float
    offset_rad: float
    freq_hz: float
    peak_t_s: np.ndarray
    peak_amp_rad: np.ndarray
    resolution_rad: float | None
    noise_rad: float
    decimation: int
    source: str
    dropped_before_s: float
    dropped_after_s: float

    @property
    def sample_rate_hz(self) -> float:
        """Median sample rate [Hz]."""
        return 1.0 / float(np.median(np.diff(self.t_s)))

    @property
    def n_cycles(self) -> float:
        """Cycles in the decay."""
        return 0.5 * (self.peak_t_s.size - 1)


def _dominant_freq(t, x):
    dt = float(np.median(np.diff(t)))
    n = x.size
    xu = np.interp(np.arange(n) * dt + t[0], t, x)
    xu = signal.detrend(xu) * np.hanning(n)
    spec = np.abs(np.fft.rfft(xu, 8 * n))
    f = np.fft.rfftfreq(8 * n, dt)
    spec[f < 2.0 / (t[-1] - t[0])] = 0.0
    return float(f[int(np.argmax(spec))])


def extrema(t, x, freq_hz):
    """Indices of alternating maxima and minima of x, at least 0.6 period apart."""
    dt = float(np.median(np.diff(t)))
    dist = max(1, int(0.6 / freq_hz / dt / 2))
    hi, _ = signal.find_peaks(x, distance=dist)
    lo, _ = signal.find_peaks(-x, distance=dist)
    idx = np.sort(np.concatenate([hi, lo]))
    kind = np.isin(idx, hi)
    keep = []
    for i, k in zip(idx, kind, strict=True):
        if keep and kind[np.searchsorted(idx, keep[-1])] == k:
            # two maxima (or minima) in a row: keep the more extreme
            if abs(x[i]) > abs(x[keep[-1]]):
                keep[-1] = i
            continue
        keep.append(i)
    return np.array(keep, dtype=int)


def _noise(x, res):
    # second differences of a smooth signal are tiny; the noise dominates them
    d2 = np.diff(x, 2)
    mad = float(np.median(np.abs(d2 - np.median(d2)))) * 1.4826 / math.sqrt(6.0)
    q = res / math.sqrt(12.0) if res else 0.0
    return max(mad, q, 1e-9)


def prepare_decay(
    rec: Recording,
    *,
    target_rate_hz: float = 100.0,
    min_cycles: float = 3.0,
    floor_counts: float = 5.0,
) -> PreparedDecay:
    """Find and clean the free decay in a recording.

    Parameters
    ----------
    rec : Recording
    target_rate_hz : float
        Decimate when the sample rate exceeds twice this [Hz].
    min_cycles : float
        Fewer cycles of free decay than this is an error.
    floor_counts : float
        The tail below this many encoder counts (or noise sigmas) is dropped.

    Returns
    -------
    PreparedDecay

    Raises
    ------
    RecordingError
        Too few cycles, or no decay.
    """
    t, x = rec.t_s, rec.theta_rad
    f0 = _dominant_freq(t, x)
    if not f0 > 0:
        raise RecordingError(f"{rec.source}: no oscillation found (expected a swinging decay)")
    idx = extrema(t, x, f0)
    if idx.size < 3:
        raise RecordingError(
            f"{rec.source}: too few cycles ({0.5 * max(idx.size - 1, 0):.1f}; "
            f"expected at least {min_cycles:g})"
        )
    mids = 0.5 * (x[idx[1:]] + x[idx[:-1]])
    half = mids[mids.size // 2 :] if mids.size > 4 else mids
    offset = float(np.median(half))
    amps = np.abs(x[idx] - offset)
    k0 = int(np.argmax(amps))
    i0 = idx[k0]
    noise = _noise(x, rec.resolution_rad)
    floor = floor_counts * max(rec.resolution_rad or 0.0, noise)
    above = np.nonzero(amps[k0:] > floor)[0]
    k1 = k0 + int(above[-1]) if above.size else k0
    i1 = min(x.size - 1, idx[k1] + int(0.25 / f0 / np.median(np.diff(t))))
    n_cyc = 0.5 * (k1 - k0)
    if n_cyc < min_cycles:
        raise RecordingError(
            f"{rec.source}: too few cycles of free decay above the resolution "
            f"({n_cyc:.1f}; expected at least {min_cycles:g})"
        )
    a_start, a_end = amps[k0], amps[k1]
    if not a_end < 0.97 * a_start:
        raise RecordingError(
            f"{rec.source}: no decay (amplitude {a_start:.4g} rad at the "
            f"release, {a_end:.4g} rad at the end; expected a free decay)"
        )
    ts, xs = t[i0 : i1 + 1], x[i0 : i1 + 1]
    sig = None if rec.sigma_rad is None else rec.sigma_rad[i0 : i1 + 1]
    dts = np.diff(ts)
    fs = 1.0 / float(np.median(dts))
    dec = 1
    uniform = np.ptp(dts) <= 1e-6 * np.median(dts) + 1e-12
    if fs > 2 * target_rate_hz and uniform and sig is None:
        dec = int(fs // target_rate_hz)
        # filter the whole recording, keep what the filter saw on both sides
        xf = signal.decimate(x - offset, dec, ftype="fir", zero_phase=True) + offset
        orig = np.arange(0, x.size, dec)
        edge = 10 * dec
        sel = (orig >= max(i0, edge)) & (orig <= min(i1, x.size - 1 - edge))
        ts, xs = t[orig[sel]], xf[sel]
        noise = max(noise / math.sqrt(dec), 1e-9)
    return PreparedDecay(
        t_s=ts - ts[0],
        theta_rad=xs,
        sigma_rad=sig,
        t0_s=float(ts[0]),
        offset_rad=offset,
        freq_hz=f0,
        peak_t_s=t[idx[k0 : k1 + 1]] - ts[0],
        peak_amp_rad=amps[k0 : k1 + 1],
        resolution_rad=rec.resolution_rad,
        noise_rad=noise,
        decimation=dec,
        source=rec.source,
        dropped_before_s=float(t[i0] - t[0]),
        dropped_after_s=float(t[-1] - t[i1]),
    )
