"""Checks of a recording before any fitting: validity, whole turns, gaps, plausibility.

`validate` refuses what is not a time series of a swing (times not strictly
increasing, NaN, too few samples, clipping) and unwraps whole turns
(between consecutive samples, and between packets separated by gaps);
`check_plausible` refuses data no pendulum produces (times or angles in
another unit), naming the likely unit and its flag. Both raise
`ident.RecordingError` naming the recording, what was found and what is
accepted.
"""

from __future__ import annotations

import math

import numpy as np

from .recording import GAP_FACTOR, Recording, RecordingError

__all__ = ["validate", "check_plausible", "PLAUSIBLE_F_HZ", "MAX_SAMPLE_INTERVAL_S"]


def _gaps(t) -> np.ndarray:
    dt = np.diff(t)
    med = float(np.median(dt))
    return np.nonzero(dt > GAP_FACTOR * med)[0]


def validate(rec: Recording, min_samples: int = 20) -> Recording:
    """Check a recording and unwrap whole turns.

    Times must be finite and strictly increasing, the angle finite, no flat
    run at an extreme (clipping). A step of more than pi between consecutive
    samples is a whole-turn wrap and is unwrapped; packets separated by a gap
    in time whose centres differ by whole turns are shifted back (a one-turn
    offset). The metadata gets ``unwrapped_jumps``, ``packet_shifts_turns``
    and ``gaps`` (start [s] and length [s] of each).

    Returns
    -------
    Recording
        The same samples, unwrapped.

    Raises
    ------
    RecordingError
    """
    t, th, src = rec.t_s, rec.theta_rad, rec.source
    if t.size < min_samples:
        raise RecordingError(f"{src}: too few samples ({t.size}; expected at least {min_samples})")
    if not np.all(np.isfinite(t)) or not np.all(np.isfinite(th)):
        bad = int(np.sum(~np.isfinite(t)) + np.sum(~np.isfinite(th)))
        raise RecordingError(f"{src}: {bad} NaN or infinite values (expected finite numbers)")
    dt = np.diff(t)
    if np.any(dt == 0):
        raise RecordingError(
            f"{src}: repeated times at sample {int(np.argmax(dt == 0)) + 1} "
            "(expected strictly increasing times)"
        )
    if np.any(dt < 0):
        raise RecordingError(
            f"{src}: times go backwards at sample "
            f"{int(np.argmax(dt < 0)) + 1} (expected strictly increasing)"
        )
    meta = dict(rec.metadata)
    notes = list(meta.get("notes", []))
    gaps = _gaps(t)
    # whole-turn wraps between consecutive samples (not across a gap in time)
    d = np.diff(th)
    jump = np.flatnonzero(np.abs(d) > math.pi)
    jump = jump[~np.isin(jump, gaps)]
    turns = np.round(d[jump] / (2 * math.pi))
    jump, turns = jump[turns != 0], turns[turns != 0]
    del d
    n_wrap = int(jump.size)
    if n_wrap:
        corr = np.zeros_like(th)
        corr[jump + 1] = turns
        th = th - (2 * math.pi) * np.cumsum(corr)
        notes.append(f"{n_wrap} whole-turn jumps between samples unwrapped")
    # whole-turn offsets between packets separated by gaps
    shifts = []
    if gaps.size:
        bounds = np.concatenate([[0], gaps + 1, [th.size]])
        c0 = 0.5 * (th[bounds[0] : bounds[1]].max() + th[bounds[0] : bounds[1]].min())
        th = th.copy()
        for a, b in zip(bounds[1:-1], bounds[2:], strict=True):
            c = 0.5 * (th[a:b].max() + th[a:b].min())
            k = round((c - c0) / (2 * math.pi))
            shifts.append(int(k))
            if k:
                th[a:b] -= 2 * math.pi * k
        if any(shifts):
            notes.append(
                f"whole-turn offsets of packets after gaps removed ({sum(map(abs, shifts))} turns)"
            )
        notes.append(
            f"{gaps.size} gaps in time (longest {float(np.max(dt[gaps])):.3g} s): predicted "
            "across, nothing interpolated"
        )
    meta["unwrapped_jumps"] = n_wrap
    meta["packet_shifts_turns"] = shifts
    meta["gaps"] = [[float(t[g]), float(dt[g])] for g in gaps[:100]]
    meta["n_gaps"] = int(gaps.size)
    meta["notes"] = notes
    # clipping: a flat run at the extreme value
    span = float(th.max() - th.min())
    for extreme in (th.max(), th.min()):
        at = th == extreme  # the extreme is a sample: exact equality
        run = _longest_run(at)
        if run >= max(5, t.size // 50) and span > 0 and _longest_run_is_not_rest(th, at):
            raise RecordingError(
                f"{src}: the angle stays at its extreme {extreme:.4g} for "
                f"{run} samples (clipped or saturated; expected a free swing)"
            )
    return Recording(t, th, rec.sigma_rad, rec.resolution_rad, src, meta)


def _longest_run(mask) -> int:
    """Length of the longest run of True (vectorised)."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    if edges.size == 0:
        return 0
    return int(np.max(edges[1::2] - edges[::2]))


def _longest_run_is_not_rest(th, at) -> bool:
    """A flat run at an extreme is clipping unless the pendulum is at rest there."""
    idx = np.nonzero(at)[0]
    # at rest means the extreme is also where the signal ends up (flat tail)
    return not (idx[-1] == th.size - 1 and np.ptp(th[-max(5, th.size // 20) :]) < 1e-9)


PLAUSIBLE_F_HZ = (0.02, 30.0)
"""Oscillation frequencies a pendulum can have [Hz]."""

MAX_SAMPLE_INTERVAL_S = 1.0
"""A pendulum decay sampled less often than this cannot be fitted [s]."""


def _turning_points(th):
    """Indices of alternate maxima and minima (sign changes of the difference)."""
    d = np.diff(th)
    nz = np.flatnonzero(d)
    if nz.size < 2:
        return np.array([], int)
    s = np.sign(d[nz])
    ch = np.flatnonzero(s[1:] != s[:-1])
    return nz[ch] + 1


def check_plausible(rec: Recording, *, accept: bool = False) -> list[str]:
    """Refuse data no pendulum produces, naming the likely unit and its flag.

    Checks (before any fitting):

    * the median sample interval above 1 s, or an oscillation frequency
      outside 0.02-30 Hz (`PLAUSIBLE_F_HZ`): times in another unit
      (milliseconds, microseconds or nanoseconds read as seconds, or the
      reverse); the unit that brings the frequency into range is named;
    * at least four swings between consecutive turning points wider than
      2.2 pi (an amplitude beyond pi that turns back, several times): a
      pendulum that passes pi goes over the top, so the angle is in degrees
      or encoder counts read as radians.

    Parameters
    ----------
    rec : Recording
    accept : bool
        Return the findings as warnings instead of raising.

    Returns
    -------
    list of str
        The findings kept as warnings (only with ``accept``).

    Raises
    ------
    RecordingError
        A finding, when not ``accept``.
    """
    t, th, src = rec.t_s, rec.theta_rad, rec.source
    found = []
    dt = float(np.median(np.diff(t)))
    spu = rec.metadata.get("seconds_per_time_unit", 1.0)
    f = _rough_freq(t, th)
    lo, hi = PLAUSIBLE_F_HZ
    if dt > MAX_SAMPLE_INTERVAL_S or (f is not None and not lo <= f <= hi):
        sugg = None
        if f is not None:
            for unit, k in (("ms", 1e-3), ("us", 1e-6), ("ns", 1e-9), ("s", 1.0)):
                if lo <= f * spu / k <= hi and k != spu:
                    sugg = unit
                    break
        what = f"sample interval {dt:.4g} s" + (f", oscillation at {f:.4g} Hz" if f else "")
        hint = (
            f"times in {sugg}? give --time-unit {sugg}"
            if sugg
            else "give --time-unit s|ms|us|ns or --time-scale SECONDS_PER_UNIT"
        )
        found.append(f"{src}: {what}, which no pendulum has ({hint})")
    tp = _turning_points(th)
    if tp.size >= 2:
        swing = np.abs(np.diff(th[tp]))
        wide = int(np.count_nonzero(swing > 2.2 * math.pi))
        if wide >= 4:
            k = rec.metadata.get("raw_angle_per_rad", 1.0)
            half_raw = 0.5 * float(np.max(swing)) * k
            unit = rec.metadata.get("angle_unit", "rad")
            if unit == "rad" and half_raw <= 200:
                hint = "degrees read as radians? give --angle-unit deg"
            elif unit == "deg" and half_raw * math.pi / 180 > math.pi:
                hint = "encoder counts read as degrees? give --angle-unit counts --counts-per-rev N"
            else:
                hint = "encoder counts read as radians? give --angle-unit counts --counts-per-rev N"
            found.append(
                f"{src}: the angle swings back and forth {wide} times over more than a turn "
                f"(up to {float(np.max(swing)):.4g} rad) without going over the top, which "
                f"no pendulum does ({hint}, or --accept-implausible)"
            )
    if found and not accept:
        raise RecordingError(found[0])
    return found


def _rough_freq(t, x) -> float | None:
    """Dominant frequency [Hz] on a uniform grid of at most 2^16 points (None if flat)."""
    n = min(t.size, 1 << 16)
    if n < 8 or np.ptp(x) == 0:
        return None
    tu = np.linspace(t[0], t[-1], n)
    xu = np.interp(tu, t, x)
    import warnings

    # an absurd clock (a time scale off by 1e300) overflows the trend's fit: the message
    # about the clock follows, without numpy's warnings on stderr before it
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        xu = xu - np.polyval(np.polyfit(tu - tu[0], xu, 1), tu - tu[0])
    xu *= np.hanning(n)
    m = 4 * n
    spec = np.abs(np.fft.rfft(xu, m))
    freqs = np.fft.rfftfreq(m, tu[1] - tu[0])
    spec[freqs < 2.0 / (t[-1] - t[0])] = 0.0
    if not np.any(spec > 0):
        return None
    return float(freqs[int(np.argmax(spec))])
