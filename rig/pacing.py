"""Pacing of the rig's loop: when each step starts, and when it was too late.

The loop (`rig.loop.run_loop`) asks its pacer three things at step n:

1. ``wait(n)``: block until the step may start and return its deadline [s]
   on the pacer's clock;
2. ``arrived(n, ts)``: the step's start ``ts`` was read on the host clock;
   return (start, deadline) as the timing statistics take them (a device's
   timer may have set both);
3. ``done(n, te)``: the step's work ended at ``te``; count an overrun and
   raise `Overrun` after more than ``max_overruns`` in a row.

Three pacers, chosen by `pacer_for`:

* `FreePacer`: fast mode, no waiting and no timing;
* `HostPacer`: absolute deadlines t0 + n dt / clock_scale on the host clock,
  slept to ``spin_s`` before each and spun the rest, so no drift builds up;
  an overrun is a step whose work ends after the next deadline;
* `DevicePacer`: the device's timer paces the loop (`Backend.device_clocked`):
  the host does not wait, the start of a step is when the device's sample
  line arrived (`Backend.sample_arrival`), and an overrun is a reply the
  device received after its next sample (the increments of its running
  total, `Backend.late_replies`).

The clock and the sleep are arguments, so that a test drives a pacer (and
the whole loop) with a scripted clock, without real time.

`RealtimeProcess` is the process's side of real time: no garbage-collector
pause and SCHED_FIFO while a clock runs, both restored after.
"""

from __future__ import annotations

import gc
import os
import time

__all__ = [
    "Overrun",
    "FreePacer",
    "HostPacer",
    "DevicePacer",
    "pacer_for",
    "RealtimeProcess",
]


class Overrun(RuntimeError):
    """More consecutive overruns than allowed: the loop stops the run as a fault."""


class FreePacer:
    """Fast mode: every step starts at once; nothing is timed or counted."""

    #: whether the loop records lateness and compute time
    timed = False

    def __init__(self) -> None:
        self.overruns = 0
        self.t0 = 0.0

    def start(self, now: float) -> None:
        """The run's clock starts at ``now`` [s] (the first deadline)."""
        self.t0 = now

    def wait(self, n: int) -> float:
        """Return at once; the deadline of step n is not defined (0.0)."""
        return 0.0

    def arrived(self, n: int, ts: float) -> tuple[float, float]:
        """(start, deadline) of step n."""
        return ts, 0.0

    def done(self, n: int, te: float) -> None:
        """Nothing to count."""


class HostPacer(FreePacer):
    """Deadlines t0 + n period on the host clock, slept and spun to.

    Parameters
    ----------
    period_s : float
        Time between deadlines on ``clock`` [s] (dt / clock_scale).
    spin_s : float
        Sleep until this long before a deadline, then spin [s].
    max_overruns : int
        Consecutive overruns tolerated; one more raises `Overrun`.
    clock, sleep : callable
        Time source [s] and sleep function (``time.perf_counter`` and
        ``time.sleep``; a test gives a scripted clock).

    Attributes
    ----------
    overruns : int
        Steps whose work ended after the next deadline.
    consecutive : int
        Overruns in a row up to the last step.
    """

    timed = True

    def __init__(
        self,
        period_s: float,
        *,
        spin_s: float,
        max_overruns: int,
        clock=time.perf_counter,
        sleep=time.sleep,
    ) -> None:
        super().__init__()
        if not period_s > 0:
            raise ValueError(f"period: expected a number > 0 [s], found {period_s!r}")
        self.period_s = float(period_s)
        self.spin_s = float(spin_s)
        self.max_overruns = int(max_overruns)
        self.clock, self.sleep = clock, sleep
        self.consecutive = 0

    def deadline(self, n: int) -> float:
        """t0 + n period [s]."""
        return self.t0 + n * self.period_s

    def wait(self, n: int) -> float:
        """Sleep to ``spin_s`` before step n's deadline, spin the rest; return the deadline."""
        deadline = self.deadline(n)
        now = self.clock()
        if deadline - now > self.spin_s:
            self.sleep(deadline - now - self.spin_s)
        while self.clock() < deadline:
            pass
        return deadline

    def arrived(self, n: int, ts: float) -> tuple[float, float]:
        """(start, deadline) of step n."""
        return ts, self.deadline(n)

    def done(self, n: int, te: float) -> None:
        """An overrun when the work of step n ended after the next deadline.

        Raises
        ------
        Overrun
            More than ``max_overruns`` overruns in a row.
        """
        if te > self.deadline(n) + self.period_s:
            self.overruns += 1
            self.consecutive += 1
            if self.consecutive > self.max_overruns:
                raise Overrun(
                    f"{self.consecutive} consecutive overruns (more than the "
                    f"{self.max_overruns} allowed) at step {n}"
                )
        else:
            self.consecutive = 0


class DevicePacer(FreePacer):
    """The device's timer paces the loop; late replies are the device's count.

    Parameters
    ----------
    backend : Backend
        A device-clocked backend (`Backend.device_clocked`), already open.
    period_s : float
        dt / clock_scale [s], for the deadlines of the timing statistics.
    max_overruns : int
        Consecutive late replies tolerated; one more raises `Overrun`.

    Attributes
    ----------
    overruns : int
        The device's running total of late replies (`Backend.late_replies`),
        those of the positioning before the first step included.
    """

    timed = True

    def __init__(self, backend, period_s: float, *, max_overruns: int) -> None:
        super().__init__()
        self.backend = backend
        self.period_s = float(period_s)
        self.max_overruns = int(max_overruns)
        self.consecutive = 0
        self._seen = 0

    def start(self, now: float) -> None:
        """Note the late replies so far (the positioning before the first step)."""
        self.t0 = now
        self._seen = self.backend.late_replies

    def wait(self, n: int) -> float:
        """Return at once (the device's timer waits): t0 + n period [s]."""
        return self.t0 + n * self.period_s

    def arrived(self, n: int, ts: float) -> tuple[float, float]:
        """(start, deadline): the device's sample line set the instant; step 0 sets t0."""
        ts = self.backend.sample_arrival
        if n == 0:
            self.t0 = ts
        return ts, self.t0 + n * self.period_s

    def done(self, n: int, te: float) -> None:
        """Each increment of the device's total is one more reply after its next sample.

        Raises
        ------
        Overrun
            More than ``max_overruns`` late replies in a row.
        """
        late_now = self.backend.late_replies
        if late_now > self._seen:
            self.consecutive += late_now - self._seen
            if self.consecutive > self.max_overruns:
                self.overruns = late_now
                raise Overrun(
                    f"{self.consecutive} consecutive late replies to the device (more "
                    f"than the {self.max_overruns} allowed) at step {n}"
                )
        else:
            self.consecutive = 0
        self._seen = self.overruns = late_now


def pacer_for(backend, dt_s: float, config, *, clock=time.perf_counter, sleep=time.sleep):
    """The pacer of a run: the device's when it keeps the time, else the host's or none.

    Parameters
    ----------
    backend : Backend
        Its ``device_clocked`` and ``clock_scale`` decide.
    dt_s : float
        Loop period [s] (device seconds).
    config : LoopConfig
        ``realtime``, ``spin_s``, ``max_overruns``.
    clock, sleep : callable
        For `HostPacer`.
    """
    period = dt_s / backend.clock_scale
    if backend.device_clocked:
        return DevicePacer(backend, period, max_overruns=config.max_overruns)
    if config.realtime:
        return HostPacer(
            period,
            spin_s=config.spin_s,
            max_overruns=config.max_overruns,
            clock=clock,
            sleep=sleep,
        )
    return FreePacer()


class RealtimeProcess:
    """No collector pause and real-time priority while a clock runs; both restored.

    Parameters
    ----------
    active : bool
        False: nothing is changed (fast mode).
    priority : int
        SCHED_FIFO priority to ask for (0: do not ask). Falls back to the
        normal scheduler where it is not permitted.

    Attributes
    ----------
    scheduler : str
        "fifo" (real-time priority obtained) or "other".
    """

    def __init__(self, active: bool, priority: int) -> None:
        self.active = bool(active)
        self.priority = int(priority)
        self.scheduler = "other"
        self._old = None
        self._gc_was = gc.isenabled()

    def enter(self) -> None:
        """Disable the collector and ask for the priority (when active)."""
        self._gc_was = gc.isenabled()
        if not self.active:
            return
        # no collector pause once a clock runs: not in the actuator's positioning
        # (device-paced too), not in the loop
        gc.disable()
        if self.priority <= 0 or not hasattr(os, "sched_setscheduler"):
            return
        try:
            old = (os.sched_getscheduler(0), os.sched_getparam(0))
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.priority))
        except (OSError, PermissionError):
            return
        self.scheduler, self._old = "fifo", old

    def exit(self) -> None:
        """Restore the scheduler and the collector as they were."""
        if self._old is not None:
            try:
                os.sched_setscheduler(0, self._old[0], self._old[1])
            except OSError:
                pass
            self._old = None
        if self._gc_was:
            gc.enable()
