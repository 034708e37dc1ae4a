"""Unit tier: the limit failsafes' detection (autopilot/vehicle/limits.py) — depth, range from
home, loss of control — and their latching, sample by sample, with no supervisor."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.config import load_autopilot_config
from autopilot.geometry import euler_to_quat, quat_to_euler
from autopilot.vehicle.limits import ROLL_PITCH_LIMIT, Limit, LimitMonitor, Sample, TrackWatch, _pitch, _roll, breaches

FS = load_autopilot_config().failsafes
LEVEL = euler_to_quat(0.0, 0.0, 0.0)
HOME = np.array([0.0, 0.0, 10.0])


def sample(t=0.0, xi=(0.0, 0.0, 10.0), q=LEVEL, xi_r=(0.0, 0.0, 10.0), epoch=1, home=HOME, flying=True):
    return Sample(t, np.array(xi, dtype=float), np.asarray(q, dtype=float),
                  None if xi_r is None else np.array(xi_r, dtype=float), epoch, home, flying)


def test_the_shipped_defaults_are_the_documented_ones():
    assert (FS.depth_max, FS.depth_min, FS.dive_margin, FS.range_max) == (60.0, 0.5, 1.0, 1000.0)
    assert (FS.xi_growth, FS.xi_tracked, FS.xi_dwell) == (5.0, 1.0, 10.0)
    assert FS.roll_max == pytest.approx(math.radians(45.0))
    assert (FS.depth_action, FS.range_action, FS.loc_action) == ("surface", "surface", "surface")


@given(depth=st.floats(0.0, 200.0), limit=st.floats(1.0, 150.0))
def test_deeper_than_the_limit_is_a_depth_breach_and_nothing_else(depth, limit):
    fs = dataclasses.replace(FS, depth_max=limit)
    got = breaches(sample(xi=(0.0, 0.0, depth), xi_r=(0.0, 0.0, depth)), fs, None)
    assert (Limit.DEPTH in got) == (depth > limit), (depth, limit, got)
    assert set(got) <= {Limit.DEPTH}
    if Limit.DEPTH in got:
        assert "FS_DEPTH_MAX" in got[Limit.DEPTH] and f"{depth:.2f} m deep" in got[Limit.DEPTH], got


def test_shallower_than_the_minimum_counts_only_while_a_dive_is_commanded():
    fs = FS                                       # depth_min 0.5 m, dive_margin 1 m
    assert Limit.DEPTH in breaches(sample(xi=(0, 0, 0.2), xi_r=(0, 0, 1.6)), fs, None)
    assert Limit.DEPTH not in breaches(sample(xi=(0, 0, 0.2), xi_r=(0, 0, 1.4)), fs, None), \
        "a reference within the margin is no dive"
    assert Limit.DEPTH not in breaches(sample(xi=(0, 0, 0.2), xi_r=(0, 0, 0.0)), fs, None), "SURFACE: no dive"
    rising = dataclasses.replace(sample(xi=(0, 0, 0.47), xi_r=(0, 0, 2.94)), surfacing=True)
    assert Limit.DEPTH not in breaches(rising, fs, None), \
        "in SURFACE a vehicle above its climbing reference is not diving (seen after a loss of control)"
    assert Limit.DEPTH not in breaches(sample(xi=(0, 0, 0.2), xi_r=None), fs, None), "no reference: no dive"
    assert Limit.DEPTH not in breaches(sample(xi=(0, 0, 0.6), xi_r=(0, 0, 10.0)), fs, None), "below the minimum"
    off = dataclasses.replace(fs, depth_min=0.0)
    assert Limit.DEPTH not in breaches(sample(xi=(0, 0, -0.3), xi_r=(0, 0, 10.0)), off, None), "0 = off"
    text = breaches(sample(xi=(0, 0, 0.2), xi_r=(0, 0, 3.0)), fs, None)[Limit.DEPTH]
    assert "FS_DEPTH_MIN 0.5 m" in text and "diving to 3.00 m" in text, text


@given(north=st.floats(-3000, 3000), east=st.floats(-3000, 3000), limit=st.floats(10.0, 2000.0))
def test_the_range_is_horizontal_from_home(north, east, limit):
    home = np.array([120.0, -40.0, 10.0])
    fs = dataclasses.replace(FS, range_max=limit)
    xi = (home[0] + north, home[1] + east, 35.0)   # the depth does not count
    got = breaches(sample(xi=xi, xi_r=xi, home=home), fs, None)
    distance = math.hypot(xi[0] - home[0], xi[1] - home[1])   # what (home + north) - home rounds to
    assert (Limit.RANGE in got) == (distance > limit), (distance, limit, got)
    assert Limit.RANGE not in breaches(sample(xi=xi, xi_r=xi, home=None), fs, None), "no home yet: no fence"
    assert Limit.RANGE not in breaches(sample(xi=xi, xi_r=xi, home=home), dataclasses.replace(fs, range_max=0.0),
                                       None), "0 = off"


def test_roll_beyond_the_limit_is_a_loss_of_control_only_where_roll_is_defined():
    for roll_deg, pitch_deg, tripped in [(44.0, 0.0, False), (46.0, 0.0, True), (-120.0, 10.0, True),
                                         (180.0, 0.0, True), (50.0, 55.0, True), (50.0, 65.0, False),
                                         (170.0, -89.0, False)]:
        q = euler_to_quat(math.radians(roll_deg), math.radians(pitch_deg), 0.3)
        got = breaches(sample(q=q), FS, None)
        assert (Limit.LOSS_OF_CONTROL in got) == tripped, (roll_deg, pitch_deg, got)
    assert ROLL_PITCH_LIMIT == pytest.approx(math.radians(60.0))
    q = euler_to_quat(math.radians(90.0), 0.0, 0.0)
    assert "roll 90.0 deg, beyond FS_ROLL_MAX 45 deg" in breaches(sample(q=q), FS, None)[Limit.LOSS_OF_CONTROL]
    assert not breaches(sample(q=q), dataclasses.replace(FS, roll_max=0.0), None), "0 = off"


def test_the_track_is_reached_after_the_dwell_below_the_threshold_and_growth_is_from_the_least_error():
    w, fs = TrackWatch(), FS                      # 1 m for 10 s
    assert w.update(0.0, 0.8, 1, fs) is None
    assert w.update(5.0, 1.2, 1, fs) is None and w.below_since is None, "above the threshold: the dwell restarts"
    assert w.update(6.0, 0.5, 1, fs) is None
    assert w.update(15.9, 0.3, 1, fs) is None and not w.tracked, "9.9 s below is not the 10 s dwell"
    assert w.update(16.0, 0.3, 1, fs) == 0.0 and w.tracked
    assert w.update(20.0, 0.05, 1, fs) == 0.0 and w.least == 0.05
    assert w.update(25.0, 3.05, 1, fs) == pytest.approx(3.0), "growth over the least error since tracked"
    assert w.update(25.1, 3.05, 2, fs) is None and not w.tracked, "a new reference: the watch starts again"
    assert w.update(26.0, 0.1, 2, fs) is None and w.below_since == 26.0
    assert w.update(27.0, None, 2, fs) is None and w.epoch is None, "no reference: nothing watched"


def _tracked_monitor(fs=FS) -> tuple[LimitMonitor, float]:
    m = LimitMonitor(fs)
    for k in range(int(fs.xi_dwell * 10) + 2):    # on the track for the dwell, at 10 Hz
        t = 0.1 * k
        assert not m.check(sample(t=t, xi=(t, 0.0, 10.0), xi_r=(t + 0.02, 0.0, 10.0))).trips
    assert m.track.tracked
    return m, t + 0.1


def test_tracking_error_regrowth_trips_loss_of_control_once():
    m, t = _tracked_monitor()
    r = m.check(sample(t=t, xi=(t, 4.9, 10.0), xi_r=(t, 0.0, 10.0)))
    assert not r.trips, "4.9 m above a least of 0.02 m is within the 5 m bound"
    r = m.check(sample(t=t + 0.1, xi=(t, 5.1, 10.0), xi_r=(t, 0.0, 10.0)))
    assert [x.limit for x in r.trips] == [Limit.LOSS_OF_CONTROL], r
    assert "tracking error 5.10 m" in r.trips[0].text and "FS_XI_GROW 5 m" in r.trips[0].text, r.trips[0].text
    assert m.latched == (Limit.LOSS_OF_CONTROL,) and m.holding == (Limit.LOSS_OF_CONTROL,)
    for k in range(50):                           # the error grows on: no second trip
        assert not m.check(sample(t=t + 0.2 + 0.1 * k, xi=(t, 6.0 + k, 10.0), xi_r=(t, 0.0, 10.0))).trips


def test_a_new_reference_resets_the_regrowth_watch_so_a_legitimate_jump_never_trips():
    m, t = _tracked_monitor()
    r = m.check(sample(t=t, xi=(t, 0.0, 10.0), xi_r=(t, 40.0, 10.0), epoch=2))
    assert not r.trips and not m.track.tracked, "a 40 m jump with a new reference is no loss of control"
    r = m.check(sample(t=t + 1, xi=(t, 0.0, 10.0), xi_r=(t, 40.0, 10.0), epoch=2))
    assert not r.trips


def test_a_trip_latches_until_acknowledged_and_trips_again_only_on_a_new_breach():
    fs = dataclasses.replace(FS, depth_max=20.0)
    m = LimitMonitor(fs)
    deep, shallow = sample(xi=(0, 0, 21.0), xi_r=(0, 0, 10.0)), sample(xi=(0, 0, 19.0), xi_r=(0, 0, 10.0))
    assert [x.limit for x in m.check(deep).trips] == [Limit.DEPTH]
    assert m.latched == (Limit.DEPTH,) and m.holding == (Limit.DEPTH,)
    assert not m.check(deep).trips, "one breach, one trip"
    r = m.check(shallow)
    assert r.ended == (Limit.DEPTH,) and not r.trips and m.holding == () and m.latched == (Limit.DEPTH,), \
        "the breach ended, but the trip stays latched until the operator selects a mode"
    assert not m.check(deep).trips, "not acknowledged: a second breach does not trip again"
    assert m.check(shallow).ended == (), "the end of a breach is reported once per trip"
    m.check(deep)
    m.acknowledge()
    assert m.latched == () and m.holding == (Limit.DEPTH,), "acknowledged while breached: held until it ends"
    assert not m.check(deep).trips, "acknowledged, but the same breach goes on"
    m.check(shallow)
    assert [x.limit for x in m.check(deep).trips] == [Limit.DEPTH], "a new breach after acknowledgement trips"
    m.reset()
    assert m.latched == () and m.holding == ()


def test_a_breach_while_not_flying_does_not_trip_until_the_vehicle_flies():
    m = LimitMonitor(FS)
    deep = dict(xi=(0, 0, 70.0), xi_r=None)
    assert not m.check(sample(flying=False, **deep)).trips and m.latched == ()
    assert [x.limit for x in m.check(sample(flying=True, **deep)).trips] == [Limit.DEPTH]


def test_several_limits_latch_and_the_latest_is_last():
    m = LimitMonitor(dataclasses.replace(FS, range_max=50.0))
    m.check(sample(xi=(0, 0, 70.0)))
    m.check(sample(xi=(60.0, 0, 70.0)))
    assert m.latched == (Limit.DEPTH, Limit.RANGE)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.booleans(), st.sampled_from(["check", "check", "ack"])), min_size=1, max_size=40))
def test_one_trip_per_breach_whatever_the_acknowledgements(events):
    """Random breached / not breached ticks and operator acknowledgements against a model of
    the rule: a breach trips when nothing is tripped; a trip is ready again once acknowledged
    and its breach has ended; `ended` is reported when a tripped limit's breach ends, once per trip."""
    m = LimitMonitor(dataclasses.replace(FS, depth_max=20.0))
    tripped = acked = last_breached = ended = False
    trips = 0
    for breached, action in events:
        if action == "ack":
            m.acknowledge()
            if tripped:
                acked = True
                tripped = last_breached
            continue
        was_tripped = tripped
        r = m.check(sample(xi=(0, 0, 25.0 if breached else 15.0), xi_r=(0, 0, 10.0)))
        want = breached and not tripped
        assert bool(r.trips) == want, (events, r)
        ends = was_tripped and last_breached and not breached and not ended
        assert bool(r.ended) == ends, (events, r)
        ended = ended or ends
        if want:
            tripped, acked, ended, trips = True, False, False, trips + 1
        elif tripped and acked and not breached:
            tripped = False
        last_breached = breached
        assert (m.latched == (Limit.DEPTH,)) == (tripped and not acked), (events, m.latched)
        assert (m.holding == (Limit.DEPTH,)) == (tripped and breached), (events, m.holding)
    breaches_begun = sum(1 for k, (b, a) in enumerate(events) if a == "check" and b)
    assert trips <= breaches_begun, "never more trips than breached ticks"


def _both_ways(steps, fs=FS):
    """Run `steps` ("check", Sample) / ("ack",) / ("reset",) through two monitors, one by
    check(Sample), one by check_tick (the control loop's, which makes no Sample and returns at
    once when nothing can change), and assert the same reports, latches, sentences and track
    watch after every step."""
    general, fast = LimitMonitor(fs), LimitMonitor(fs)
    reports = []
    for step in steps:
        if step[0] == "check":
            s = step[1]
            a = general.check(s)
            b = fast.check_tick(s.t, s.xi, s.q, s.xi_r, s.reference_epoch, s.home, s.flying, s.surfacing)
            assert a == b, (s, a, b)
            reports.append(a)
        elif step[0] == "ack":
            general.acknowledge()
            fast.acknowledge()
        else:
            general.reset()
            fast.reset()
        assert (general.latched, general.holding, general.texts) == (fast.latched, fast.holding, fast.texts), step
        assert vars(general.track) == vars(fast.track), step
    return reports


def test_check_tick_trips_like_check_across_depth_range_roll_and_growth():
    """A scripted flight that reaches the track, dives past FS_DEPTH_MAX, leaves the range
    fence, rolls past FS_ROLL_MAX, rises while a dive is commanded and lets ξ̃ grow, with
    acknowledgements and a disarm: the same trips at the same steps, with the same texts."""
    fs = dataclasses.replace(FS, depth_max=20.0, range_max=50.0)
    steps, t = [], 0.0

    def check(xi, xi_r, q=LEVEL, **kw):
        nonlocal t
        t += 0.1
        steps.append(("check", sample(t=t, xi=xi, xi_r=xi_r, q=q, **kw)))

    for k in range(110):                                   # on the track for the dwell
        check((0.1 * k, 0.0, 10.0), (0.1 * k + 0.02, 0.0, 10.0))
    for depth in (19.9, 20.0, 20.01, 21.0, 19.0):          # past FS_DEPTH_MAX and back
        check((11.0, 0.0, depth), (11.0, 0.0, depth))
    steps.append(("ack",))
    for north in (49.0, 50.0, 50.5, 60.0, 10.0):           # out of the fence and back
        check((north, 0.0, 10.0), (north, 0.0, 10.0))
    steps.append(("ack",))
    for roll_deg in (44.0, 45.0, 45.5, 90.0, 170.0, 30.0):  # past FS_ROLL_MAX and back
        q = euler_to_quat(math.radians(roll_deg), 0.1, 0.2)
        check((10.0, 0.0, 10.0), (10.0, 0.0, 10.0), q=q)
    check((10.0, 0.0, 10.0), (10.0, 0.0, 10.0), q=euler_to_quat(math.radians(80.0), math.radians(70.0), 0.0))
    steps.append(("ack",))
    check((10.0, 0.0, 0.3), (10.0, 0.0, 3.0))               # shallow while diving
    check((10.0, 0.0, 0.3), (10.0, 0.0, 3.0), flying=False)
    check((10.0, 0.0, 0.3), (10.0, 0.0, 3.0))
    steps.append(("reset",))
    for k in range(110):                                    # the track again, then ξ̃ grows
        check((0.1 * k, 0.0, 10.0), (0.1 * k + 0.02, 0.0, 10.0))
    for y in (4.9, 5.0, 5.1, 7.0, 0.0):
        check((11.0, y, 10.0), (11.0, 0.0, 10.0))
    reports = _both_ways(steps, fs)
    tripped = [(k, trip.limit) for k, r in enumerate(reports) for trip in r.trips]
    assert [limit for _, limit in tripped] == [Limit.DEPTH, Limit.RANGE, Limit.LOSS_OF_CONTROL, Limit.DEPTH,
                                               Limit.LOSS_OF_CONTROL], tripped
    assert [k for k, _ in tripped] == [112, 117, 122, 127, 242], tripped
    assert sum(1 for r in reports if r.ended) >= 3


@settings(max_examples=200, deadline=None)
@given(st.lists(st.one_of(
    st.tuples(st.just("check"), st.floats(-70.0, 70.0), st.floats(-1.0, 25.0), st.floats(-1.0, 25.0),
              st.floats(-math.pi, math.pi), st.floats(-1.5, 1.5), st.booleans(), st.booleans(), st.booleans()),
    st.just(("ack",)), st.just(("reset",))), min_size=1, max_size=60))
def test_check_tick_agrees_with_check_on_random_ticks(events):
    fs = dataclasses.replace(FS, depth_max=20.0, range_max=50.0, xi_dwell=0.2)
    steps = []
    for k, e in enumerate(events):
        if e[0] != "check":
            steps.append(e)
            continue
        _, north, depth, depth_r, roll, pitch, flying, surfacing, no_ref = e
        s = sample(t=0.1 * k, xi=(north, 0.1 * k, depth), xi_r=None if no_ref else (north, 0.0, depth_r),
                   q=euler_to_quat(roll, pitch, 0.0), flying=flying)
        steps.append(("check", dataclasses.replace(s, surfacing=surfacing)))
    _both_ways(steps, fs)


@settings(max_examples=300, deadline=None)
@given(st.tuples(*[st.floats(-1.0, 1.0)] * 4).filter(lambda v: sum(c * c for c in v) > 1e-6))
def test_roll_and_pitch_are_quat_to_euler_s_bit_for_bit(v):
    """The limits read roll and pitch from the quaternion without a rotation matrix; they are
    the displayed Euler angles exactly, so a sentence and a trip agree with the telemetry."""
    q = np.array(v) / math.sqrt(sum(c * c for c in v))
    roll, pitch, _ = quat_to_euler(q)
    assert (_roll(*q), _pitch(*q)) == (roll, pitch)
