"""The loop's pacer driven by a scripted clock: deadlines, overruns, the stop, the safe state.

No test here waits for real time: the clock is a counter that the fake sleep
and every reading advance (one reading costs TICK seconds), so the spin-wait
ends and every number below follows from the script.
"""

import json
import math

import pytest

from rig import LoopConfig, RigFault, RunRecord, SimBackend, run_loop
from rig.pacing import DevicePacer, HostPacer, Overrun, pacer_for
from stability import LoopParameters

#: seconds one reading of the fake clock costs (it must advance, or a spin never ends)
TICK = 1e-5


class FakeClock:
    """A scripted host clock [s]: ``sleep`` advances it, each reading adds TICK."""

    def __init__(self, t=0.0):
        self.t = float(t)
        self.sleeps = []

    def clock(self):
        self.t += TICK
        return self.t

    def sleep(self, s):
        assert s > 0, "the pacer never asks to sleep a negative time"
        self.sleeps.append(s)
        self.t += s


def _host(fake, period=0.035, spin=0.002, max_overruns=3):
    p = HostPacer(
        period, spin_s=spin, max_overruns=max_overruns, clock=fake.clock, sleep=fake.sleep
    )
    p.start(fake.clock())
    return p


def test_host_pacer_keeps_absolute_deadlines_without_drift():
    fake = FakeClock()
    pacer = _host(fake)
    n_steps = round(10.0 / 0.035)  # a 10 s run at the paper's dt
    for n in range(n_steps):
        deadline = pacer.wait(n)
        assert deadline == pytest.approx(pacer.t0 + n * 0.035, abs=1e-12)
        # the step starts at its deadline, two readings late at most (the pacer's look
        # at the time and its spin's last): no drift builds up
        assert deadline <= fake.t <= deadline + 2 * TICK + 1e-12
        fake.t += 0.004  # the step's work: 4 ms
        pacer.done(n, fake.clock())
    # every step but the first slept to spin_s before its deadline, then spun
    assert len(fake.sleeps) == n_steps - 1
    assert all(s == pytest.approx(0.035 - 0.004 - 0.002, abs=5 * TICK) for s in fake.sleeps)
    assert pacer.overruns == 0


def test_host_pacer_counts_overruns_and_stops_after_max_in_a_row():
    # step n overruns when its work ends after deadline n + 1 (deadlines 5 ms apart):
    # 7 ms from its deadline overruns once and the next step catches up; 12 ms in a row
    # never catch up
    fake = FakeClock()
    pacer = _host(fake, period=0.005, max_overruns=3)
    work = [0.001, 0.007, 0.001, 0.012, 0.012, 0.012, 0.012]  # ok, late, ok, then 4 late
    overrun_after = []
    with pytest.raises(
        Overrun, match=r"4 consecutive overruns \(more than the 3 allowed\) at step 6"
    ):
        for n, w in enumerate(work):
            pacer.wait(n)
            fake.t += w
            pacer.done(n, fake.clock())
            overrun_after.append(pacer.overruns)
    # a step that keeps up resets the run of overruns; the total keeps counting
    assert overrun_after == [0, 1, 1, 2, 3, 4]
    assert pacer.overruns == 5 and pacer.consecutive == 4


class _Device:
    """What a device-clocked backend shows the pacer: its late-reply total and sample times."""

    device_clocked = True
    clock_scale = 16.0

    def __init__(self):
        self.late_replies = 2  # two late during the positioning, before the first step
        self.sample_arrival = None


def test_device_pacer_takes_the_device_s_times_and_late_replies():
    dev = _Device()
    pacer = pacer_for(dev, 0.035, LoopConfig(100, max_overruns=2))
    assert isinstance(pacer, DevicePacer) and pacer.period_s == 0.035 / 16.0
    pacer.start(0.0)
    script = [0, 0, 1, 0, 2, 1]  # new late replies the device reports after each step
    seen = []
    with pytest.raises(Overrun, match=r"3 consecutive late replies .* at step 5"):
        for n, new in enumerate(script):
            assert pacer.wait(n) == pytest.approx(pacer.t0 + n * pacer.period_s)
            # the device's sample lines, each 0.1 ms later than the last against its timer
            dev.sample_arrival = 100.0 + n * (pacer.period_s + 1e-4)
            ts, deadline = pacer.arrived(n, ts=-1.0)  # the host's reading is not used
            assert ts == dev.sample_arrival and ts - deadline == pytest.approx(n * 1e-4)
            dev.late_replies += new
            pacer.done(n, ts + 1e-3)
            seen.append(pacer.overruns)
    # the total includes the positioning's two; 1 then 2 in a row are within the limit
    assert seen == [2, 2, 3, 3, 5]
    assert pacer.overruns == 6


class _SlowBackend(SimBackend):
    """A simulated pendulum whose angle takes 12 ms of the fake clock to read."""

    fake = None

    def _read(self):
        self.fake.t += 0.012
        return super()._read()


def test_overruns_stop_the_loop_with_the_drive_at_zero_on_a_fake_clock(tmp_path):
    p = LoopParameters.from_abar(0.98, 0.19, dt_s=0.005)
    fake = FakeClock()
    be = _SlowBackend(p)
    be.fake = fake
    with pytest.raises(RigFault, match="4 consecutive overruns") as ei:
        run_loop(
            be,
            p,
            LoopConfig(100, realtime=True, max_overruns=3),
            record=RunRecord(tmp_path / "o.csv", {}),
            clock=fake.clock,
            sleep=fake.sleep,
        )
    r = ei.value.result
    # each step's 12 ms read ends after the next 5 ms deadline: steps 0..3 overrun, and
    # the fourth in a row (more than 3) stops the run after its sample is recorded
    assert r.steps == 4 and r.timing.overruns == 4 and r.stopped == "fault"
    assert be.safe_state and be.last_drive == 0.0
    meta = json.loads((tmp_path / "o.json").read_text())
    assert meta["final_drive"] == 0.0 and meta["safe_state"] and meta["complete"] is False
    # lateness on the fake clock: step n starts n * 12 ms after t0, n * 7 ms after its
    # deadline n * 5 ms (plus the readings' ticks)
    late = [0.012 * n - 0.005 * n for n in range(4)]
    assert r.timing.lateness_max_s == pytest.approx(late[-1], abs=100 * TICK)
    assert not fake.sleeps  # always behind: the pacer never slept
    assert math.isfinite(r.timing.drift_s)
