"""The rig's loop: `stability.virtual_step` against a backend, paced or fast.

At step n (deadline t0 + n dt):

1. theta_n = backend.read_angle();
2. drive_n, f''_v,n = stability.virtual_step(state, params, theta_n)
   (eq. 2, then the fifth-order Runge-Kutta step of eq. 1);
3. drive_n clamped to the drive limit, backend.write_drive(drive_n)
   (a simulated pendulum advances one dt here, by stability.real_step);
4. the sample is appended to the record and fed to the classifier.

With ``realtime`` the loop sleeps to just before each absolute deadline and
spins the rest, so no drift builds up; a late step still runs and is
counted. Without it the loop does not wait and produces exactly the same
samples (only the timing columns differ).

Safety: on Ctrl-C, any exception, or more than ``max_overruns`` consecutive
overruns (a step whose work ends after the next deadline; on a device-clocked
backend, a reply the device received after its next sample, counted from the
increments of the device's running total), the backend is put
in its safe state (zero drive) and closed, the record is closed and kept, and
`RunInterrupted` (Ctrl-C) or `RigFault` is raised carrying the partial result.
"""

from __future__ import annotations

import dataclasses
import gc
import math
import os
import time
from dataclasses import dataclass

import numpy as np

from stability import LoopParameters, initial_state, parameter_vector, virtual_step
from stability.step import STATE_PHI, second_difference

from .backends import Backend
from .classify import ClassifierConfig, FinalState, StreamClassifier
from .record import RunRecord

__all__ = [
    "LoopConfig",
    "Timing",
    "LoopResult",
    "RigFault",
    "RunInterrupted",
    "run_loop",
]


@dataclass(frozen=True)
class LoopConfig:
    """How to run the loop.

    Parameters
    ----------
    n_steps : int
        Number of loop steps (round(duration / dt)).
    phi0_rad : float
        Initial angle of the virtual pendulum [rad] (at rest).
    realtime : bool
        Host pacing at absolute deadlines n dt.
    drive_limit_rad : float or None
        |drive| is clamped to this [rad]; None for no limit. A backend with a
        limit of its own (`Backend.drive_limit_rad`, a rig's DAC range and
        actuator travel) is clamped at the smaller of the two.
    max_overruns : int
        Consecutive overruns tolerated before the run is stopped as a fault
        (on a device-clocked backend: consecutive late replies).
    spin_s : float
        In real time, sleep until this long before the deadline, then spin [s].
    zero_drive : bool
        A free decay: the virtual pendulum is not run and the drive is 0.
    rt_priority : int
        In real time, ask the OS for SCHED_FIFO at this priority for the
        duration of the run (falls back to the normal scheduler where it is
        not permitted; the result says which was used); 0 to not ask.
    """

    n_steps: int
    phi0_rad: float = 0.3
    realtime: bool = False
    drive_limit_rad: float | None = None
    max_overruns: int = 5
    spin_s: float = 0.002
    zero_drive: bool = False
    rt_priority: int = 10

    def __post_init__(self):
        if isinstance(self.n_steps, bool) or int(self.n_steps) != self.n_steps or self.n_steps < 1:
            raise ValueError(f"n_steps: expected a whole number >= 1, found {self.n_steps!r}")
        if not math.isfinite(self.phi0_rad):
            raise ValueError(f"phi0: expected a finite number, found {self.phi0_rad!r}")
        if self.drive_limit_rad is not None and not self.drive_limit_rad > 0:
            raise ValueError(f"drive-limit: expected a number > 0, found {self.drive_limit_rad!r}")
        if int(self.max_overruns) != self.max_overruns or self.max_overruns < 0:
            raise ValueError(
                f"max-overruns: expected a whole number >= 0, found {self.max_overruns!r}"
            )


@dataclass(frozen=True)
class Timing:
    """Real-time pacing figures of a run [s].

    Attributes
    ----------
    lateness_p50_s, lateness_p99_s, lateness_max_s : float
        Percentiles of (start of step n) - (t0 + n dt).
    overruns : int
        Steps whose work ended after the next deadline.
    drift_s : float
        The last step's start against its deadline n dt.
    compute_p99_s : float
        99th percentile of the per-step compute time.
    scheduler : str
        "fifo" (real-time priority obtained) or "other".
    """

    lateness_p50_s: float
    lateness_p99_s: float
    lateness_max_s: float
    overruns: int
    drift_s: float
    compute_p99_s: float
    scheduler: str = "other"

    def to_dict(self) -> dict:
        """Plain dict."""
        return dict(self.__dict__)


@dataclass(frozen=True)
class LoopResult:
    """What a run produced.

    Attributes
    ----------
    steps : int
        Steps completed.
    theta_final_rad, phi_final_rad : float
        Last theta_n and phi_n [rad].
    final : FinalState or None
        Classification (None for a free decay).
    timing : Timing or None
        None in fast mode.
    stopped : str
        "completed", "interrupted" or "fault".
    message : str or None
        What stopped the run early.
    record : str or None
        Path of the record's CSV.
    """

    steps: int
    theta_final_rad: float | None
    phi_final_rad: float | None
    final: FinalState | None
    timing: Timing | None
    stopped: str
    message: str | None
    record: str | None


class RigFault(RuntimeError):
    """A run stopped by a fault (exit 1); ``result`` holds what was done."""

    def __init__(self, message: str, result: LoopResult):
        super().__init__(message)
        self.result = result


class RunInterrupted(KeyboardInterrupt):
    """A run stopped by Ctrl-C (exit 130); ``result`` holds what was done."""

    def __init__(self, result: LoopResult):
        super().__init__("interrupted")
        self.result = result


def _timing(late: np.ndarray, comp: np.ndarray, overruns: int, sched: str) -> Timing | None:
    if late.size == 0:
        return None
    return Timing(
        float(np.percentile(late, 50)),
        float(np.percentile(late, 99)),
        float(late.max()),
        int(overruns),
        float(late[-1]),
        float(np.percentile(comp, 99)),
        sched,
    )


def _raise_priority(priority: int):
    """Try SCHED_FIFO; return (name of the scheduler in use, how to restore)."""
    if priority <= 0 or not hasattr(os, "sched_setscheduler"):
        return "other", None
    try:
        old = (os.sched_getscheduler(0), os.sched_getparam(0))
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, PermissionError):
        return "other", None
    return "fifo", old


def _restore_priority(old) -> None:
    if old is not None:
        try:
            os.sched_setscheduler(0, old[0], old[1])
        except OSError:
            pass


def run_loop(
    backend: Backend,
    params: LoopParameters,
    config: LoopConfig,
    *,
    record: RunRecord | None = None,
    classifier: ClassifierConfig | None = None,
    on_sample=None,
    until=None,
    clock=time.perf_counter,
    sleep=time.sleep,
) -> LoopResult:
    """Run the coupled loop (or a free decay) on a backend.

    Parameters
    ----------
    backend : Backend
        Opened here, and always left in its safe state and closed.
    params : LoopParameters
        Nominal parameters of the virtual pendulum and the coupling.
    config : LoopConfig
    record : RunRecord, optional
        Written as the run goes and closed at the end, however it ends.
    classifier : ClassifierConfig, optional
        Classify the final state (ignored for a free decay).
    on_sample : callable, optional
        ``on_sample(n, t_s, theta_rad)`` after each recorded step (for example
        a live estimator); it runs inside the loop, so keep it short.
    until : callable, optional
        ``until(n, classifier_state) -> bool`` after each classified step
        (with ``classifier``; `rig.classify.classifier_update`'s state
        array): True ends the run there, completed after n + 1 steps (a run
        that stops once it has settled, `rig.trace`).
    clock, sleep : callable
        Time source [s] and sleep function (for tests).

    Returns
    -------
    LoopResult

    Raises
    ------
    RunInterrupted
        Ctrl-C; the backend is safe and the record closed.
    RigFault
        Any other failure, including too many consecutive overruns.
    """
    dt = params.dt_s
    p = parameter_vector(params)
    x = initial_state(config.phi0_rad, params.delay_steps)
    lim = config.drive_limit_rad
    cls = None
    if classifier is not None and not config.zero_drive:
        cls = StreamClassifier(classifier)
    n_total = int(config.n_steps)
    late = np.empty(n_total)
    comp = np.empty(n_total)
    d1 = d2 = 0.0 if config.zero_drive else config.phi0_rad
    theta = phi = None
    overruns = consecutive = 0
    n = 0
    stopped, message, error = "completed", None, None
    gc_was = gc.isenabled()
    sched, old_sched = "other", None
    device_paced = bool(getattr(backend, "device_clocked", False))
    host_paced = config.realtime and not device_paced
    timed = config.realtime or device_paced
    try:
        _warm_up(x, p, cls)  # before the device starts its clock
        if timed:
            # no collector pause once a clock runs: not in the actuator's
            # positioning (device-paced too), not in the loop
            gc.disable()
            sched, old_sched = _raise_priority(int(config.rt_priority))
        backend.open(initial_drive=d1, dt_s=dt)
        backend.warm_up()
        late_seen = backend.late_replies  # late before the first step (positioning)
        dev_lim = backend.drive_limit_rad
        if dev_lim is not None:
            lim = dev_lim if lim is None else min(lim, dev_lim)
        t0 = clock()
        period = dt / backend.clock_scale
        for n in range(n_total):
            deadline = t0 + n * period
            if host_paced:
                now = clock()
                if deadline - now > config.spin_s:
                    sleep(deadline - now - config.spin_s)
                while clock() < deadline:
                    pass
            ts = clock()
            theta = backend.read_angle()
            if device_paced:
                # the device's timer set this instant: time from its sample line
                ts = backend.sample_arrival
                if n == 0:
                    t0 = ts
                    deadline = ts
            if config.zero_drive:
                drive, fv, phi = 0.0, math.nan, math.nan
            else:
                drive, fv = virtual_step(x, p, theta)
                phi = x[STATE_PHI]
                if lim is not None and abs(drive) > lim:
                    drive = math.copysign(lim, drive)
            backend.write_drive(drive)
            fr = second_difference(drive, d1, d2, dt)
            d2, d1 = d1, drive
            te = clock()
            if timed:
                late[n] = ts - deadline
                comp[n] = te - ts
            if record is not None:
                if timed:
                    record.append(n, n * dt, theta, phi, fv, fr, drive, late[n], comp[n])
                else:
                    record.append(n, n * dt, theta, phi, fv, fr, drive)
            if cls is not None:
                cls.update(theta, phi)
                if until is not None and until(n, cls.state):
                    n_total = n + 1
                    if on_sample is not None:
                        on_sample(n, n * dt, theta)
                    break
            if on_sample is not None:
                on_sample(n, n * dt, theta)
            if device_paced:
                # the device counts late replies in a running total: each increment
                # is one more reply that reached it after its next sample
                late_now = backend.late_replies
                if late_now > late_seen:
                    consecutive += late_now - late_seen
                    if consecutive > config.max_overruns:
                        overruns = late_now
                        raise _Overrun(
                            f"{consecutive} consecutive late replies to the device (more "
                            f"than the {config.max_overruns} allowed) at step {n}"
                        )
                else:
                    consecutive = 0
                late_seen = overruns = late_now
            elif host_paced:
                if te > deadline + period:
                    overruns += 1
                    consecutive += 1
                    if consecutive > config.max_overruns:
                        raise _Overrun(
                            f"{consecutive} consecutive overruns (more than the "
                            f"{config.max_overruns} allowed) at step {n}"
                        )
                else:
                    consecutive = 0
        n = n_total
    except KeyboardInterrupt as exc:
        stopped, message, error = "interrupted", "interrupted (Ctrl-C)", exc
    except _Overrun as exc:
        stopped, message, error = "fault", str(exc), exc
    except Exception as exc:  # a device or any other fault
        # a device's own fault says what happened; anything else is named by its kind
        from .backends import BackendError

        said = str(exc) if isinstance(exc, BackendError) else f"{type(exc).__name__}: {exc}"
        stopped, message, error = "fault", said, exc
    finally:
        _restore_priority(old_sched)
        if gc_was:
            gc.enable()
        safe_error = None
        try:
            backend.close()
        except Exception as exc:  # keep the record even if the device is gone
            safe_error = exc
    steps = record.rows if record is not None else n  # steps fully done
    timing = _timing(late[:steps], comp[:steps], overruns, sched) if timed else None
    final = cls.result() if cls is not None else None
    result = LoopResult(
        steps=steps,
        theta_final_rad=None if theta is None else float(theta),
        phi_final_rad=None if (phi is None or not math.isfinite(phi)) else float(phi),
        final=final,
        timing=timing,
        stopped=stopped,
        message=message if safe_error is None else f"{message}; safe state failed: {safe_error}",
        record=None if record is None else str(record.path),
    )
    if record is not None:
        record.close(
            {
                "stopped": stopped,
                "message": result.message,
                "steps": steps,
                "safe_state": bool(backend.safe_state),
                "final_drive": backend.last_drive,
                "final_state": None if final is None else final.to_dict(),
                "timing": None if timing is None else timing.to_dict(),
            }
        )
        if result.record != str(record.path):  # a completed replacement renamed into place
            result = dataclasses.replace(result, record=str(record.path))
    if stopped == "interrupted":
        raise RunInterrupted(result) from error
    if stopped == "fault":
        raise RigFault(result.message, result) from error
    if safe_error is not None:
        raise RigFault(f"safe state failed: {safe_error}", result) from safe_error
    return result


class _Overrun(RuntimeError):
    pass


def _warm_up(x, p, cls) -> None:
    """Load every compiled function once on scratch copies, before the clock starts."""
    virtual_step(x.copy(), p, 0.0)
    second_difference(0.0, 0.0, 0.0, p[0])
    if cls is not None:
        StreamClassifier(cls.config).update(0.0, 0.0)
