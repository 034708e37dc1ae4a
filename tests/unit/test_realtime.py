"""Unit tier: waiting for a real-time deadline (sleep, then spin), the platform settings and
their fallback when the kernel refuses, and the [realtime] declarations.

Deterministic: the clock and the timer are fakes, the kernel a stand-in for `os`; no test
here waits on wall time (the timing targets are benchmarks/bench_autopilot.py's).
"""

from __future__ import annotations

import asyncio
import errno
import os
import re
from types import SimpleNamespace

import pytest

from autopilot.config import DEFAULT_AUTOPILOT, ConfigError, RealTime, load_autopilot_config
from autopilot.config.schema import PARAM, SECTION
from autopilot.runtime import realtime
from autopilot.runtime.clock import AsyncioTimer, Clock, Timer, TimerFd, make_timer, wait_until
from autopilot.runtime.main import build_parser, realtime_flags
from autopilot.runtime.scheduler import RealTimeScheduler


class FakeClock(Clock):
    """Time that moves only when told; every reading costs `read_cost` s (a spin makes progress)."""

    def __init__(self, t: float = 0.0, read_cost: float = 0.0):
        self.t, self.read_cost, self.readings = t, read_cost, 0

    def now(self) -> float:
        self.readings += 1
        self.t += self.read_cost
        return self.t


class FakeTimer(Timer):
    """Wakes `late` s after the time asked for, recording each request."""

    name = "fake"

    def __init__(self, clock: FakeClock, late: float):
        self.clock, self.late, self.asked = clock, late, []

    async def sleep_until(self, t: float) -> None:
        self.asked.append(t)
        self.clock.t = max(self.clock.t, t + self.late)


def wait(deadline, clock, timer, margin, *, busy=False, yield_step=1e-5):
    yields = []

    async def yield_():
        yields.append(clock.t)
        clock.t += yield_step

    asyncio.run(wait_until(deadline, clock, timer, margin, busy=busy, yield_=yield_))
    return yields


def test_sleeps_until_the_margin_before_the_deadline_then_yields_until_it():
    clock = FakeClock(0.0)
    timer = FakeTimer(clock, late=3e-5)
    yields = wait(2.5e-3, clock, timer, margin=2e-4)
    assert timer.asked == [pytest.approx(2.3e-3)], "one sleep, to the margin before the deadline"
    assert yields, "the margin was not spun"
    assert all(t < 2.5e-3 for t in yields), "yielded at or after the deadline"
    assert 2.5e-3 <= clock.t < 2.5e-3 + 1e-5, f"returned at {clock.t}, not at the first reading past the deadline"
    assert len(yields) == pytest.approx((2e-4 - 3e-5) / 1e-5, abs=1)


def test_a_timer_later_than_the_margin_means_no_spin_and_a_late_return():
    clock = FakeClock(0.0)
    timer = FakeTimer(clock, late=1e-3)    # asyncio's timer against a 0.2 ms margin
    yields = wait(2.5e-3, clock, timer, margin=2e-4)
    assert timer.asked == [pytest.approx(2.3e-3)] and yields == []
    assert clock.t == pytest.approx(3.3e-3), "the wait should end when the late timer fires"


def test_within_the_margin_it_never_sleeps_and_a_passed_deadline_returns_at_once():
    clock = FakeClock(1.0)
    timer = FakeTimer(clock, late=0.0)
    wait(1.0 + 1e-4, clock, timer, margin=2e-4)
    assert timer.asked == [], "slept although the deadline was within the margin"
    clock = FakeClock(5.0)
    yields = wait(4.0, clock, timer, margin=2e-4)
    assert timer.asked == [] and yields == [] and clock.readings == 1


def test_busy_spin_holds_the_loop_without_yielding_and_returns_at_the_deadline():
    clock = FakeClock(0.0, read_cost=1e-6)
    timer = FakeTimer(clock, late=2e-5)
    yields = wait(2.5e-3, clock, timer, margin=2e-4, busy=True)
    assert yields == [], "a busy spin yielded to the event loop"
    assert 2.5e-3 <= clock.t <= 2.5e-3 + 1e-6 + 1e-12
    assert clock.readings == pytest.approx((2e-4 - 2e-5) / 1e-6, abs=3), "the spin did not read the clock"


def test_a_zero_margin_only_sleeps():
    clock = FakeClock(0.0)
    timer = FakeTimer(clock, late=5e-6)
    yields = wait(2.5e-3, clock, timer, margin=0.0)
    assert timer.asked == [pytest.approx(2.5e-3)] and yields == [] and clock.t == pytest.approx(2.505e-3)


def test_the_scheduler_waits_with_its_timer_and_margin():
    clock = FakeClock(0.0, read_cost=1e-5)       # the real yield does not move a fake clock: reading it does
    timer = FakeTimer(clock, late=0.0)
    sched = RealTimeScheduler(clock, spin=3e-4, timer=timer)
    asyncio.run(sched.sleep_until(1e-2))
    assert timer.asked == [pytest.approx(1e-2 - 3e-4, abs=2e-5)] and clock.t >= 1e-2
    with pytest.raises(ValueError, match="non-negative"):
        RealTimeScheduler(clock, spin=-1e-4)


def test_make_timer_names_its_fallback():
    timer, why = make_timer("asyncio")
    assert isinstance(timer, AsyncioTimer) and why is None
    with pytest.raises(ValueError, match="unknown timer"):
        make_timer("hpet")


def test_a_platform_without_timerfd_gets_asyncios_timer_and_the_reason(monkeypatch):
    import autopilot.runtime.clock as clock

    def no_timerfd():
        raise OSError("this C library has no timerfd_create (a Linux interface)")
    monkeypatch.setattr(clock, "TimerFd", no_timerfd)
    timer, why = make_timer("timerfd")
    assert isinstance(timer, AsyncioTimer)
    assert why == ("no timerfd here (this C library has no timerfd_create (a Linux interface)): "
                   "asyncio's timer, up to 1 ms late, is used")


@pytest.mark.skipif(not hasattr(os, "sched_getaffinity"), reason="Linux only")
def test_timerfd_wakes_at_its_absolute_time_and_closes():
    timer = TimerFd()                         # Linux has had timerfd since 2.6.25: none is a failure
    import time

    async def main():
        t = time.monotonic() + 0.01
        await timer.sleep_until(t)
        woke = time.monotonic()
        await timer.sleep_until(woke - 1.0)       # a time already passed: at once
        return t, woke
    t, woke = asyncio.run(main())
    assert woke >= t, f"woke {t - woke} s before its time"
    timer.close()
    assert timer.fd == -1


def test_scheduler_falls_back_to_asyncios_timer_with_one_warning(monkeypatch):
    def refuse():
        raise OSError("this C library has no timerfd_create (a Linux interface)")
    monkeypatch.setattr("autopilot.runtime.clock.TimerFd", refuse)
    sched, warning = realtime.scheduler(RealTime(timer="timerfd", spin_margin=2e-4), FakeClock())
    assert isinstance(sched.timer, AsyncioTimer)
    assert warning.startswith("WARNING no timerfd here") and "spin_margin 0.0002 s is below its 1 ms" in warning
    sched, warning = realtime.scheduler(RealTime(timer="timerfd", spin_margin=1.5e-3), FakeClock())
    assert "below" not in warning


# -- the platform settings -------------------------------------------------------------------------------
class FakeKernel:
    """The `os` calls realtime.apply makes, recording them; `refuse` maps a call to an errno."""

    SCHED_FIFO, SCHED_RR = os.SCHED_FIFO, os.SCHED_RR
    sched_param = staticmethod(lambda priority: SimpleNamespace(sched_priority=priority))

    def __init__(self, cpus=(0, 1), refuse=()):
        self.cpus, self.refuse, self.calls = set(cpus), dict(refuse), []

    def _call(self, name, *args):
        if name in self.refuse:
            raise OSError(self.refuse[name], os.strerror(self.refuse[name]))
        self.calls.append((name, *args))

    def sched_getaffinity(self, pid):
        return set(self.cpus)

    def sched_setaffinity(self, pid, cpus):
        self._call("sched_setaffinity", set(cpus))

    def sched_setscheduler(self, pid, policy, param):
        self._call("sched_setscheduler", policy, param.sched_priority)


def test_defaults_change_nothing():
    kernel = FakeKernel()
    assert realtime.apply(RealTime(), sched=kernel, mlockall=lambda flags: pytest.fail("mlockall")) == []
    assert kernel.calls == []


def test_pinning_and_fifo_priority_are_applied_and_reported():
    kernel, locked = FakeKernel(), []
    lines = realtime.apply(RealTime(cpu=1, priority=50, lock_memory=True), sched=kernel, mlockall=locked.append)
    assert kernel.calls == [("sched_setaffinity", {1}), ("sched_setscheduler", os.SCHED_FIFO, 50)]
    assert locked == [3], "mlockall(MCL_CURRENT | MCL_FUTURE)"
    assert lines == ["pinned to CPU 1", "SCHED_FIFO priority 50", "memory locked"]
    kernel = FakeKernel()
    realtime.apply(RealTime(priority=10, policy="rr"), sched=kernel)
    assert kernel.calls == [("sched_setscheduler", os.SCHED_RR, 10)]


def test_a_refused_priority_is_one_clear_warning_and_the_run_goes_on():
    kernel = FakeKernel(refuse={"sched_setscheduler": errno.EPERM})
    lines = realtime.apply(RealTime(cpu=0, priority=50), sched=kernel)
    assert kernel.calls == [("sched_setaffinity", {0})], "pinning should still apply"
    assert lines[0] == "pinned to CPU 0"
    warnings = [line for line in lines if line.startswith("WARNING")]
    assert len(warnings) == 1 and len(lines) == 2
    assert "SCHED_FIFO priority 50 refused" in warnings[0] and "CAP_SYS_NICE" in warnings[0]
    assert "time-sharing" in warnings[0]


def test_a_refused_mlockall_is_a_warning():
    def refuse(flags):
        raise OSError(errno.ENOMEM, os.strerror(errno.ENOMEM))
    lines = realtime.apply(RealTime(lock_memory=True), sched=FakeKernel(), mlockall=refuse)
    assert len(lines) == 1 and lines[0].startswith("WARNING mlockall refused")


def test_a_cpu_the_process_may_not_use_is_an_error_naming_the_allowed_ones():
    kernel = FakeKernel(cpus=(0, 1))
    with pytest.raises(realtime.RealTimeError, match=r"CPU 5 is not one this process may run on \(0, 1\)"):
        realtime.apply(RealTime(cpu=5, priority=50), sched=kernel)
    assert kernel.calls == [], "nothing may be applied before the error"


# -- declarations, file and command line --------------------------------------------------------------------
def test_the_realtime_table_is_declared_with_its_defaults_and_is_optional(tmp_path):
    sec = SECTION["realtime"]
    assert not sec.required
    assert {p.name for p in sec.params} == set(RealTime.__dataclass_fields__)
    assert RealTime() == RealTime(**{p.name: p.default for p in sec.params})
    assert PARAM["realtime.spin_margin"].unit == "s"
    assert load_autopilot_config().realtime == RealTime()
    file = tmp_path / "autopilot.toml"
    file.write_text(DEFAULT_AUTOPILOT.read_text() + '\n[realtime]\ncpu = 1\npriority = 50\ntimer = "asyncio"\n'
                    'spin_margin = 1.5e-3\ngc_freeze = false\n')
    rt = load_autopilot_config(file).realtime
    assert rt == RealTime(cpu=1, priority=50, timer="asyncio", spin_margin=1.5e-3, gc_freeze=False)


@pytest.mark.parametrize("line, message", [
    ("priority = 100", "realtime.priority must be in [0, 99], got 100"),
    ("cpu = -2", "realtime.cpu must be in [-1, 1023], got -2"),
    ('timer = "hpet"', "realtime.timer must be one of timerfd, asyncio"),
    ("spin_margin = 0.5", "realtime.spin_margin must be in [0, 0.01], got 0.5"),
    ('policy = "batch"', "realtime.policy must be one of fifo, rr"),
])
def test_bad_realtime_values_are_refused_naming_the_key(tmp_path, line, message):
    file = tmp_path / "autopilot.toml"
    file.write_text(DEFAULT_AUTOPILOT.read_text() + f"\n[realtime]\n{line}\n")
    with pytest.raises(ConfigError, match=re.escape(message)):
        load_autopilot_config(file)


def test_command_line_flags_lay_over_the_file_through_the_declarations():
    args = build_parser().parse_args(["--vehicle-link", "udpin:127.0.0.1:1", "--cpu", "1", "--rt-priority", "50"])
    assert realtime_flags(args) == {"realtime.cpu": 1, "realtime.priority": 50}
    config = load_autopilot_config().with_values(realtime_flags(args))
    assert config.realtime == RealTime(cpu=1, priority=50)
    assert realtime_flags(build_parser().parse_args(["--vehicle-link", "udpin:127.0.0.1:1"])) == {}
    with pytest.raises(ConfigError, match=r"realtime\.priority must be in \[0, 99\], got 120"):
        load_autopilot_config().with_values({"realtime.priority": 120})


@pytest.mark.skipif(not hasattr(os, "sched_getaffinity"), reason="Linux only")
def test_the_autopilot_refuses_a_cpu_it_may_not_use_or_a_priority_out_of_range_before_opening_a_link(
        tmp_path, capsys):
    from autopilot.runtime.main import main
    allowed = os.sched_getaffinity(0)
    cpu = max(allowed) + 1
    args = ["--vehicle-link", "udpin:127.0.0.1:1", "--state-dir", str(tmp_path / "state")]
    assert main([*args, "--cpu", str(cpu)]) == 2
    err = capsys.readouterr().err
    assert f"realtime.cpu: CPU {cpu} is not one this process may run on" in err, err
    assert main([*args, "--rt-priority", "120"]) == 2
    err = capsys.readouterr().err
    assert "realtime.priority must be in [0, 99], got 120" in err, err
    assert os.sched_getaffinity(0) == allowed, "the refused start changed the process's CPUs"
