"""Preparing free decays: events, release, tail, equilibrium offset, decimation.

1. The dominant frequency from the spectrum of the detrended angle.
2. The extrema (scipy.signal.find_peaks on the angle and its negative, at
   least 0.6 of a period apart); a recording that starts at rest (a first
   run of samples within the noise, then a swing) has its first turning
   point at the end of that run, and a held turning point (a plateau) ends
   where the pendulum leaves it.
3. Events (`split_events`): the amplitude of a free decay never grows.
   The turning-point amplitudes |theta_k - c_k| (c_k the local equilibrium,
   the running median of the midpoints of consecutive extrema) are walked in
   order; a new event starts where the amplitude rises again by more than
   10 % and two noise floors (a new release, a push, or the hand lifting the
   pendulum), or where, after a gap in time longer than a period, the
   amplitude exceeds what the decay before the gap explains (1.3 times the
   exponential extrapolation of its last swings). Each event starts at its
   largest turning point (the release) and ends with the last extremum above
   the floor (5 counts, or 5 sigma of the noise); events shorter than
   ``min_cycles`` (the hand's motion) are dropped and listed.
4. The equilibrium offset of each event: the median of the midpoints of
   consecutive maximum/minimum pairs of its second half (an encoder's zero
   is rarely the hanging position).
5. Decimation: above ``target_rate_hz`` x 2 the uniformly sampled angle is
   low-pass filtered and decimated (scipy.signal.resample_poly, a Kaiser
   FIR, zero phase): quantisation errors at high rates are correlated from
   sample to sample, and filtering decorrelates and averages them. Records
   with gaps or jitter beyond 1 % are not decimated (nothing is
   interpolated).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal

from stability.limits import check_decimation

from .recording import GAP_FACTOR, Recording, RecordingError

__all__ = ["PreparedDecay", "prepare_decay", "extrema", "DecayEvent", "split_events"]

RISE_FRACTION = 0.10
"""A turning-point amplitude this much above the previous one (plus two noise floors)
starts a new event."""

GAP_EXCESS = 1.3
"""After a gap, an amplitude this many times the decay's extrapolation starts a new event."""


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
        Durations of the recording before the release and after the tail [s].
    peak_gap_after : ndarray of bool
        For each extremum but the last: a gap in time lies before the next.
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
    peak_gap_after: np.ndarray | None = None

    @property
    def sample_rate_hz(self) -> float:
        """Median sample rate [Hz]."""
        return 1.0 / float(np.median(np.diff(self.t_s)))

    @property
    def n_cycles(self) -> float:
        """Cycles in the decay."""
        return 0.5 * (self.peak_t_s.size - 1)


@dataclass(frozen=True)
class DecayEvent:
    """One free decay found in a recording.

    Attributes
    ----------
    start, stop : int
        Sample indices of the release and of the end of the decay (inclusive).
    t_start_s, t_stop_s : float
        Their times in the recording's clock [s].
    release_amplitude_rad : float
        Amplitude at the release [rad].
    cycles : float
        Cycles above the floor.
    reason : str
        Why the event starts here ("start of the recording", "amplitude rises
        again", "amplitude after a gap beyond the decay's").
    """

    start: int
    stop: int
    t_start_s: float
    t_stop_s: float
    release_amplitude_rad: float
    cycles: float
    reason: str

    def to_dict(self) -> dict:
        """Plain dict."""
        return {
            "t_start_s": self.t_start_s,
            "t_stop_s": self.t_stop_s,
            "release_amplitude_rad": self.release_amplitude_rad,
            "cycles": self.cycles,
            "reason": self.reason,
        }


def _dominant_freq(t, x):
    """Dominant frequency [Hz] on a uniform grid of at most 2^16 points."""
    n = min(x.size, 1 << 16)
    tu = np.linspace(t[0], t[-1], n)
    xu = np.interp(tu, t, x)
    xu = signal.detrend(xu) * np.hanning(n)
    m = 8 * n
    spec = np.abs(np.fft.rfft(xu, m))
    f = np.fft.rfftfreq(m, tu[1] - tu[0])
    spec[f < 2.0 / (t[-1] - t[0])] = 0.0
    return float(f[int(np.argmax(spec))])


def extrema(t, x, freq_hz, *, right_edges: bool = False):
    """Indices of alternating maxima and minima of x, at least 0.6 period apart.

    Parameters
    ----------
    t, x : ndarray
    freq_hz : float
    right_edges : bool
        Give the last sample of a flat top (where a held pendulum leaves it)
        instead of its middle.
    """
    dt = float(np.median(np.diff(t)))
    dist = max(1, int(0.6 / freq_hz / dt / 2))
    hi, phi = signal.find_peaks(x, distance=dist, plateau_size=1)
    lo, plo = signal.find_peaks(-x, distance=dist, plateau_size=1)
    if right_edges:
        hi, lo = phi["right_edges"], plo["right_edges"]
    idx = np.concatenate([hi, lo])
    kind = np.concatenate([np.ones(hi.size, bool), np.zeros(lo.size, bool)])
    order = np.argsort(idx, kind="stable")
    idx, kind = idx[order], kind[order]
    keep: list[int] = []
    kinds: list[bool] = []
    for i, k in zip(idx, kind, strict=True):
        if keep and kinds[-1] == k:
            # two maxima (or minima) in a row: keep the more extreme
            if (x[i] > x[keep[-1]]) == k and x[i] != x[keep[-1]]:
                keep[-1] = i
            continue
        keep.append(int(i))
        kinds.append(bool(k))
    return np.array(keep, dtype=int)


def _noise(x, res):
    # second differences of a smooth signal are tiny; the noise dominates them
    d2 = np.diff(x, 2)
    mad = float(np.median(np.abs(d2 - np.median(d2)))) * 1.4826 / math.sqrt(6.0)
    q = res / math.sqrt(12.0) if res else 0.0
    return max(mad, q, 1e-9)


def _with_start(t, x, idx, floor):
    """Add the end of an initial rest (a release at the first samples) as a turning point."""
    if idx.size == 0:
        return idx
    first = idx[0]
    # the start is a turning point if the signal moves monotonically away from it
    # towards the first extremum (which is then of the other kind)
    seg = x[: first + 1]
    if seg.size < 3:
        return idx
    toward = np.sign(x[first] - x[0])
    if toward == 0:
        return idx
    d = np.diff(seg) * toward
    if np.any(d < -2 * floor):
        return idx
    rest = np.flatnonzero(np.abs(seg - x[0]) > 2 * floor)
    i0 = int(rest[0]) - 1 if rest.size else 0
    if i0 < 0 or i0 >= first:
        return idx
    return np.concatenate([[i0], idx])


def _running_centre(x, idx, gap=None):
    mids = 0.5 * (x[idx[1:]] + x[idx[:-1]])
    if gap is not None and np.any(~gap):
        mids = np.where(gap, np.nan, mids)  # a pair across a gap is not a half-swing
    if mids.size == 0 or np.all(np.isnan(mids)):
        return np.full(idx.size, float(np.median(x)))
    # centre at extremum k from the midpoints around it (5-point running median)
    c = np.empty(idx.size)
    for k in range(idx.size):
        lo, hi = max(0, k - 3), min(mids.size, k + 2)
        w = mids[lo:hi]
        w = w[np.isfinite(w)]
        c[k] = float(np.median(w)) if w.size else float(np.nanmedian(mids))
    return c


def _gap_between(t, idx, dtmed):
    """True for each pair of consecutive extrema with a gap in time between them."""
    if idx.size < 2:
        return np.zeros(0, bool)
    dt = np.diff(t)
    big = dt > GAP_FACTOR * dtmed
    cum = np.concatenate([[0], np.cumsum(big)])
    return (cum[idx[1:]] - cum[idx[:-1]]) > 0


def split_events(
    rec: Recording, *, min_cycles: float = 3.0, floor_counts: float = 5.0
) -> tuple[list[DecayEvent], list[dict], float]:
    """Find the free decays in a recording (see the module notes, step 3).

    Parameters
    ----------
    rec : Recording
    min_cycles : float
        An event with fewer cycles above the floor is dropped.
    floor_counts : float
        The floor in encoder counts (or noise sigmas).

    Returns
    -------
    (list of DecayEvent, list of dict, float)
        The events kept, the stretches dropped (t_start_s, t_stop_s, cycles,
        reason) and the dominant frequency [Hz].

    Raises
    ------
    RecordingError
        No oscillation, or no event with enough cycles.
    """
    t, x = rec.t_s, rec.theta_rad
    f0 = _dominant_freq(t, x)
    if not f0 > 0:
        raise RecordingError(f"{rec.source}: no oscillation found (expected a swinging decay)")
    noise = _noise(x, rec.resolution_rad)
    floor = floor_counts * max(rec.resolution_rad or 0.0, noise)
    dtmed = float(np.median(np.diff(t)))
    # extrema packet by packet: no pairing of turning points across a gap in time
    cuts = np.concatenate([[0], np.flatnonzero(np.diff(t) > GAP_FACTOR * dtmed) + 1, [t.size]])
    parts = []
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        if b - a >= 5:
            parts.append(a + extrema(t[a:b], x[a:b], f0))
    idx = np.concatenate(parts) if parts else np.array([], int)
    idx = _with_start(t, x, idx, max(rec.resolution_rad or 0.0, 3 * noise))
    if idx.size < 3:
        raise RecordingError(
            f"{rec.source}: too few cycles ({0.5 * max(idx.size - 1, 0):.1f}; "
            f"expected at least {min_cycles:g})"
        )
    gap = _gap_between(t, idx, dtmed)
    c = _running_centre(x, idx, gap)
    amp = np.abs(x[idx] - c)
    starts = [(0, "start of the recording")]
    for k in range(1, idx.size):
        if amp[k] <= floor:
            continue
        if gap[k - 1]:
            s0 = starts[-1][0]
            ks = [j for j in range(max(s0, k - 7), k) if amp[j] > floor]
            lam = 0.0
            if len(ks) >= 3:
                tt, aa = t[idx[ks]], np.log(amp[ks])
                lam = max(0.0, -float(np.polyfit(tt - tt[0], aa, 1)[0]))
            pred = amp[k - 1] * math.exp(-lam * (t[idx[k]] - t[idx[k - 1]]))
            if amp[k] > GAP_EXCESS * pred + 2 * floor:
                starts.append((k, "amplitude after a gap beyond the decay's"))
            continue
        if amp[k] > (1 + RISE_FRACTION) * amp[k - 1] + 2 * floor:
            starts.append((k, "amplitude rises again"))
    events, dropped = [], []
    bounds = [s for s, _ in starts] + [idx.size]
    for (s, why), e in zip(starts, bounds[1:], strict=True):
        ks = np.arange(s, e)
        k0 = int(ks[int(np.argmax(amp[ks]))])
        above = np.flatnonzero(amp[k0:e] > floor)
        k1 = k0 + int(above[-1]) if above.size else k0
        cyc = 0.5 * (k1 - k0)
        t_a, t_b = float(t[idx[s]]), float(t[idx[e - 1]])
        if cyc < min_cycles:
            if e - s <= 1:
                continue  # a lone turning point before the next start: nothing dropped
            dropped.append(
                {
                    "t_start_s": t_a,
                    "t_stop_s": t_b,
                    "cycles": cyc,
                    "reason": "fewer cycles than a decay needs (hand motion or a short swing)",
                }
            )
            continue
        if k0 > s:
            dropped.append(
                {
                    "t_start_s": t_a,
                    "t_stop_s": float(t[idx[k0]]),
                    "cycles": 0.5 * (k0 - s),
                    "reason": "before the release (amplitude still rising)",
                }
            )
        i0 = int(idx[k0])
        i_next = int(idx[e]) if e < idx.size else x.size
        quarter = int(0.25 / f0 / dtmed)
        i1 = int(min(x.size - 1, idx[k1] + quarter, max(i_next - 1, idx[k1])))
        events.append(
            DecayEvent(
                i0,
                i1,
                float(t[i0]),
                float(t[i1]),
                float(amp[k0]),
                cyc,
                why if k0 == s else why + " (release at its largest turning point)",
            )
        )
    if not events:
        big = amp[amp > floor]
        if big.size >= 2 * min_cycles and big[-1] >= 0.97 * big.max():
            raise RecordingError(
                f"{rec.source}: no decay (amplitude {big.max():.4g} rad at most, "
                f"{big[-1]:.4g} rad at the end; expected a free decay, not a driven or "
                "coupled swing)"
            )
        best = max((d["cycles"] for d in dropped), default=0.0)
        raise RecordingError(
            f"{rec.source}: too few cycles of free decay above the resolution "
            f"({best:.1f}; expected at least {min_cycles:g})"
        )
    return events, dropped, f0


def _release_edge(x, i0, floor):
    """The last sample of a held turning point (a plateau within the floor) from i0 on."""
    j = i0
    while j + 1 < x.size and abs(x[j + 1] - x[i0]) <= floor:
        j += 1
    return j


def prepare_decay(
    rec: Recording,
    *,
    target_rate_hz: float = 100.0,
    min_cycles: float = 3.0,
    floor_counts: float = 5.0,
    event: DecayEvent | None = None,
    freq_hz: float | None = None,
) -> PreparedDecay:
    """Find and clean the free decay in a recording (or one event of it).

    Parameters
    ----------
    rec : Recording
    target_rate_hz : float
        Decimate when the sample rate exceeds twice this [Hz].
    min_cycles : float
        Fewer cycles of free decay than this is an error.
    floor_counts : float
        The tail below this many encoder counts (or noise sigmas) is dropped.
    event : DecayEvent, optional
        The event to prepare (default: the longest of `split_events`).
    freq_hz : float, optional
        The recording's dominant frequency, if known [Hz].

    Returns
    -------
    PreparedDecay

    Raises
    ------
    RecordingError
        Too few cycles, or no decay.
    """
    t, x = rec.t_s, rec.theta_rad
    if event is None:
        evs, _, freq_hz = split_events(rec, min_cycles=min_cycles, floor_counts=floor_counts)
        event = max(evs, key=lambda e: e.cycles)
    f0 = freq_hz or _dominant_freq(t, x)
    noise = _noise(x, rec.resolution_rad)
    floor = floor_counts * max(rec.resolution_rad or 0.0, noise)
    i0, i1 = event.start, event.stop
    # the event's own extrema; a held release leaves at the end of its plateau
    seg_t, seg_x = t[i0 : i1 + 1], x[i0 : i1 + 1]
    idx = extrema(seg_t, seg_x, f0)
    hold = max(rec.resolution_rad or 0.0, 3 * noise)
    quarter = max(1, int(0.25 / f0 / float(np.median(np.diff(seg_t)))))
    if idx.size and idx[0] <= quarter:
        idx = idx.copy()
        idx[0] = 0
    else:
        idx = np.concatenate([[0], idx])
    r = _release_edge(seg_x, 0, hold)
    if r > 0 and (idx.size < 2 or r < idx[1]):
        i0 += r
        idx = idx.copy()
        idx[0] = r
        idx = idx - r
        idx = idx[idx >= 0]
        seg_t, seg_x = t[i0 : i1 + 1], x[i0 : i1 + 1]
    if idx.size < 3:
        raise RecordingError(
            f"{rec.source}: too few cycles ({0.5 * max(idx.size - 1, 0):.1f}; "
            f"expected at least {min_cycles:g})"
        )
    mids = 0.5 * (seg_x[idx[1:]] + seg_x[idx[:-1]])
    half = mids[mids.size // 2 :] if mids.size > 4 else mids
    offset = float(np.median(half))
    amps = np.abs(seg_x[idx] - offset)
    above = np.flatnonzero(amps > floor)
    k1 = int(above[-1]) if above.size else 0
    n_cyc = 0.5 * k1
    if n_cyc < min_cycles:
        raise RecordingError(
            f"{rec.source}: too few cycles of free decay above the resolution "
            f"({n_cyc:.1f}; expected at least {min_cycles:g})"
        )
    a_start, a_end = amps[0], amps[k1]
    if not a_end < 0.97 * a_start:
        raise RecordingError(
            f"{rec.source}: no decay (amplitude {a_start:.4g} rad at the "
            f"release, {a_end:.4g} rad at the end; expected a free decay, not a driven or "
            "coupled swing)"
        )
    idx = idx[: k1 + 1]
    dtmed = float(np.median(np.diff(seg_t)))
    gap_after = _gap_between(seg_t, idx, dtmed)
    ts, xs = seg_t, seg_x
    sig = None if rec.sigma_rad is None else rec.sigma_rad[i0 : i1 + 1]
    dts = np.diff(ts)
    fs = 1.0 / dtmed
    dec = 1
    uniform = float(np.ptp(dts)) <= 0.01 * dtmed
    if fs > 2 * target_rate_hz and uniform and sig is None:
        dec = int(min(fs / target_rate_hz, 2.0**62) + 1e-6)
        # filter the whole recording's stretch around the event, keep what the
        # filter saw on both sides
        pad = min(i0, x.size - 1 - i1, 20 * dec)
        a, b = i0 - pad, i1 + pad
        if b - a + 1 < 20 * dec:  # fewer than 20 samples would remain: not decimated
            dec = 1
    if dec > 1:  # planned against the memory limit, naming what set the clock
        src = str(rec.metadata.get("time_source", ""))
        flag = "--sample-rate" if src.startswith("sample rate") else f"the clock of {rec.source}"
        check_decimation(flag, dec, b - a + 1)
        xf = signal.resample_poly(x[a : b + 1] - offset, 1, dec, padtype="line") + offset
        orig = a + np.arange(xf.size) * dec
        edge = 0 if pad >= 20 * dec else 20 * dec
        sel = (orig >= i0 + max(0, edge - (i0 - a))) & (orig <= min(i1, b - edge))
        if np.count_nonzero(sel) >= 20:
            ts, xs = t[orig[sel]], xf[sel]
            noise = max(noise / math.sqrt(dec), 1e-9)
        else:
            dec = 1
    t_rel0 = float(ts[0])
    return PreparedDecay(
        t_s=ts - t_rel0,
        theta_rad=xs,
        sigma_rad=sig,
        t0_s=t_rel0,
        offset_rad=offset,
        freq_hz=f0,
        peak_t_s=seg_t[idx] - t_rel0,
        peak_amp_rad=amps[: k1 + 1],
        resolution_rad=rec.resolution_rad,
        noise_rad=noise,
        decimation=dec,
        source=rec.source,
        dropped_before_s=float(seg_t[0] - t[0]),
        dropped_after_s=float(t[-1] - seg_t[-1]),
        peak_gap_after=gap_after,
    )
