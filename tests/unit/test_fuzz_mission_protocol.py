"""Fuzzing the mission protocol: two ground stations, each on its own GCS link, interleave
MISSION_COUNT / ITEM_INT / REQUEST_INT / REQUEST / REQUEST_LIST / ACK / CLEAR_ALL /
SET_CURRENT at random while time passes (timeouts, re-requests, cancellations), through the
GCS service into the mission runner, whose store is a real file in a temporary directory.

The properties, checked after every step:
- the mission in force (runner, protocol and file on disk alike) changes only together with a
  MISSION_ACK ACCEPTED, and is then exactly what that station sent in that transfer: as many
  items as its latest MISSION_COUNT, each one it sent at that position since — never half a
  mission, never a mix of two stations' or two transfers' items; CLEAR_ALL / COUNT 0 accepted
  leave it empty;
- every reply goes to the station that asked (addressed to it, on its link), re-requests and
  cancellations after a timeout to the station uploading; a download is the mission in force.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, rule

from fuzzing import HANG_S, budget, messages, note, watchdog, wire
from gcs_fakes import FakeLink, QuietVehicle
from pymavlink.dialects.v20 import common as M

from autopilot.config import load_autopilot_config
from autopilot.guidance.envelope import Envelope
from autopilot.links.gcs.params import ParamTable
from autopilot.links.gcs.service import GcsService
from autopilot.links.gcs.telemetry import Snapshot
from autopilot.mission.items import GeodeticOrigin, Mission, MissionItem, waypoint_item
from autopilot.mission.runner import MissionRunner
from autopilot.mission.store import MissionStore, read_mission
from autopilot.mission.validation import Ok, validate

CONFIG = load_autopilot_config()
ENV = Envelope()
ORIGIN = GeodeticOrigin(43.5, -2.0, 0.0)
A, B = (255, 190), (250, 1)
PEERS = (A, B)
MISSION_KINDS = {"MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "MISSION_COUNT", "MISSION_ITEM_INT",
                 "MISSION_CURRENT"}


def _route(points, command=M.MAV_CMD_NAV_WAYPOINT) -> list[MissionItem]:
    return [waypoint_item(i, p, ORIGIN, command=command) for i, p in enumerate(points)]


#: each station's missions: every prefix of each is a valid mission (checked below), plus one
#: that validation refuses; A's and B's items differ, so a mix would show.
POOL = {
    A: [_route([[40, 0, 5], [40, 40, 8], [0, 40, 8], [0, -40, 6], [-40, -40, 6]]),
        _route([[60, 10, 3], [60, 70, 3]]),
        _route([[30, 0, 5]]) + [MissionItem(1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT,
                                             param1=5.0, x=435_000_000, y=-20_000_000, z=-5.0)]],
    B: [_route([[-50, 0, 10], [-50, 50, 10], [50, 50, 12]]),
        _route([[0, 80, 2]]),
        _route([[-30, 0, 4], [-30, 0, 4]])],
}
for _peer, _missions in POOL.items():
    for _m in _missions[:2]:
        for _n in range(len(_m) + 1):
            assert isinstance(validate(_m[:_n], ENV, ORIGIN), Ok), (_peer, _n)
    assert not isinstance(validate(_missions[2], ENV, ORIGIN), Ok)
assert not {i.key() for m in POOL[A] for i in m} & {i.key() for m in POOL[B] for i in m}, "a mix must show"
#: the store's directory: in memory where there is one (its fsyncs cost nothing there)
SCRATCH = "/dev/shm" if Path("/dev/shm").is_dir() else None
PREVIOUS = Mission.of(_route([[20, 20, 4], [20, 80, 4]]))


Vehicle = QuietVehicle


def snapshot() -> Snapshot:
    return Snapshot(time_boot_ms=0, custom_mode=0, armed=False, critical=False)


def keys(mission) -> tuple[bytes, ...]:
    return tuple(item.key() for item in mission)


seqs = st.integers(0, 7) | st.sampled_from([65535, 500])
mission_types = st.sampled_from([M.MAV_MISSION_TYPE_MISSION] * 4 + [M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY,
                                                                     M.MAV_MISSION_TYPE_ALL, 7])
vehicle_targets = st.sampled_from([(1, 1)] * 6 + [(0, 0), (1, 0), (7, 1)])


class TwoStations(RuleBasedStateMachine):
    def __init__(self):
        super().__init__()
        self._watchdog = watchdog(HANG_S * 3)
        self._watchdog.__enter__()
        self.dir = Path(tempfile.mkdtemp(prefix="fuzz-mission-", dir=SCRATCH))
        self.store = MissionStore(self.dir / "mission.json")
        self.now = 0.0
        self.links = {A: FakeLink(pack=True), B: FakeLink(pack=True)}
        self.runner: MissionRunner | None = None
        self.service: GcsService | None = None
        self.mission_now: tuple[bytes, ...] = ()    # what the model says is in force
        self.counts = {A: None, B: None}            # each station's latest MISSION_COUNT (type mission)
        self.sent = {A: {}, B: {}}                  # seq → item keys each station sent since that COUNT
        self.plan = {A: [], B: []}                  # the items each station answers requests with
        self.requested = {A: None, B: None}         # the seq the vehicle last asked each station for

    def teardown(self):
        shutil.rmtree(self.dir, ignore_errors=True)
        self._watchdog.__exit__(None, None, None)

    # -- start -----------------------------------------------------------------------------
    @initialize(previous=st.booleans())
    def start(self, previous):
        """A vehicle with an empty store, or with a mission stored before (loaded at start)."""
        if previous:
            self.store.save(PREVIOUS)
        self.runner = MissionRunner(self.store, lambda: ENV, ORIGIN)
        self.runner.load()
        self.mission_now = keys(self.runner.items)
        assert self.mission_now == (keys(PREVIOUS) if previous else ())
        self.service = GcsService([self.links[A], self.links[B]], CONFIG, ParamTable(CONFIG), Vehicle(), snapshot,
                                  lambda c: None, sysid=1, compid=1, params_path=None, mission=self.runner.protocol)

    # -- what the stations send ------------------------------------------------------------------
    def _send(self, peer, msg, target=(1, 1)):
        """Send `msg` from `peer` on its link; check what came back (on which link, to whom)."""
        before = {p: len(link.sent) for p, link in self.links.items()}
        in_force = keys(self.runner.items)
        self.service.handle(self.links[peer], wire(msg, peer), self.now)
        replies = {p: [m for m in link.sent[before[p]:] if m.get_type() in MISSION_KINDS]
                   for p, link in self.links.items()}
        other = B if peer == A else A
        assert not replies[other], f"a reply to {peer} went to the other station's link: {replies[other]}"
        mine = replies[peer]
        for m in mine:
            assert m.get_type() == "MISSION_CURRENT" or (m.target_system, m.target_component) == peer, \
                f"{m} answers {peer}"
        if target[0] not in (0, 1) or target[1] not in (0, 1):
            assert not mine, "a message for another vehicle is not answered"
        self._acks(peer, msg, mine, in_force)
        for m in mine:
            if m.get_type() == "MISSION_REQUEST_INT":
                self.requested[peer] = m.seq
            elif m.get_type() == "MISSION_ITEM_INT":
                assert m.seq < len(self.runner.items) and \
                    MissionItem.from_message(wire(m, (1, 1))) == self.runner.items[m.seq], \
                    "a downloaded item is the item in force"
            elif m.get_type() == "MISSION_COUNT" and m.mission_type == M.MAV_MISSION_TYPE_MISSION:
                assert m.count == len(self.runner.items)
        return mine

    def _acks(self, peer, msg, replies, in_force):
        """The mission in force changed iff an ACCEPTED ACK for a mission went out, and to what."""
        accepted = [m for m in replies if m.get_type() == "MISSION_ACK" and m.type == M.MAV_MISSION_ACCEPTED
                    and m.mission_type in (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_ALL)]
        for m in replies:
            if m.get_type() == "MISSION_ACK":
                assert m.type in M.enums["MAV_MISSION_RESULT"] and m.type != M.MAV_MISSION_RESULT_ENUM_END, m
        now = keys(self.runner.items)
        if not accepted:
            assert now == in_force, f"the mission in force changed without an ACCEPTED ACK (after {msg})"
            return
        assert len(accepted) == 1, replies
        kind = msg.get_type()
        note(f"ACCEPTED after {kind}")
        if kind == "MISSION_CLEAR_ALL" or (kind == "MISSION_COUNT" and msg.count == 0):
            assert now == (), "CLEAR_ALL / COUNT 0 accepted: no mission"
        else:
            assert kind in ("MISSION_ITEM_INT", "MISSION_ITEM"), f"ACCEPTED after {kind}"
            count = self.counts[peer]
            assert count is not None and len(now) == count, \
                f"ACCEPTED to {peer}: {len(now)} items in force, its MISSION_COUNT said {count}"
            for seq, key in enumerate(now):
                assert key in self.sent[peer].get(seq, ()), \
                    f"ACCEPTED to {peer}, but item {seq} in force is not one it sent at {seq} in this transfer"
        self.mission_now = now

    @rule(peer=st.sampled_from(PEERS), which=st.integers(0, 2), n=st.integers(0, 5) | st.sampled_from([501, 65535]),
          mission_type=mission_types, to=vehicle_targets)
    def count(self, peer, which, n, mission_type, to):
        """MISSION_COUNT for the first n items of one of its missions (n beyond: it cannot answer)."""
        if mission_type == M.MAV_MISSION_TYPE_MISSION and to[0] in (0, 1) and to[1] in (0, 1):   # ours or broadcast
            self.counts[peer], self.sent[peer] = n, {}
            self.plan[peer] = POOL[peer][which][:n]
        self._send(peer, M.MAVLink_mission_count_message(*to, n, mission_type), to)

    @rule(peer=st.sampled_from(PEERS), which=st.integers(0, 2), n=st.integers(1, 5),
          upto=st.just(10) | st.integers(0, 4))
    def upload(self, peer, which, n, upto):
        """MISSION_COUNT for 1..all items of one of its missions, then the items asked for, as a
        ground station does; it stops after `upto` answers (the steps after it interleave)."""
        n = 1 + (n - 1) % len(POOL[peer][which])
        self.count(peer, which, n, M.MAV_MISSION_TYPE_MISSION, (1, 1))
        for _ in range(upto):
            self.answer(peer)

    def _item(self, peer, seq):
        if seq < len(self.plan[peer]):
            item = self.plan[peer][seq]
            self.sent[peer].setdefault(seq, set()).add(item.key())
            self._send(peer, item.to_message(1, 1))

    @rule(peer=st.sampled_from(PEERS))
    def answer(self, peer):
        """The item the vehicle last asked this station for (the normal flow)."""
        if self.requested[peer] is not None:
            self._item(peer, self.requested[peer])

    @rule(peer=st.sampled_from(PEERS), seq=seqs)
    def item(self, peer, seq):
        """An item of its own mission at any position: repeated, early, late, after the end."""
        self._item(peer, seq)

    @rule(peer=st.sampled_from(PEERS), msg=messages(M.MAVLink_mission_item_int_message, target_system=1,
                                                    target_component=1))
    def garbage_item(self, peer, msg):
        """A MISSION_ITEM_INT with any field values."""
        decoded = wire(msg, peer)
        if decoded.mission_type == M.MAV_MISSION_TYPE_MISSION:
            self.sent[peer].setdefault(decoded.seq, set()).add(MissionItem.from_message(decoded).key())
        self._send(peer, msg)

    @rule(peer=st.sampled_from(PEERS), mission_type=mission_types)
    def request_list(self, peer, mission_type):
        self._send(peer, M.MAVLink_mission_request_list_message(1, 1, mission_type))

    @rule(peer=st.sampled_from(PEERS), seq=seqs, legacy=st.booleans(), mission_type=mission_types)
    def request(self, peer, seq, legacy, mission_type):
        cls = M.MAVLink_mission_request_message if legacy else M.MAVLink_mission_request_int_message
        self._send(peer, cls(1, 1, seq, mission_type))

    @rule(peer=st.sampled_from(PEERS), result=st.sampled_from([M.MAV_MISSION_ACCEPTED, M.MAV_MISSION_ERROR,
                                                                M.MAV_MISSION_OPERATION_CANCELLED]))
    def ack(self, peer, result):
        """A station's MISSION_ACK: the end of its download, or it cancels its upload."""
        self._send(peer, M.MAVLink_mission_ack_message(1, 1, result, M.MAV_MISSION_TYPE_MISSION))

    @rule(peer=st.sampled_from(PEERS), mission_type=mission_types)
    def clear(self, peer, mission_type):
        self._send(peer, M.MAVLink_mission_clear_all_message(1, 1, mission_type))

    @rule(peer=st.sampled_from(PEERS), seq=seqs)
    def set_current(self, peer, seq):
        replies = self._send(peer, M.MAVLink_mission_set_current_message(1, 1, seq))
        current = [m for m in replies if m.get_type() == "MISSION_CURRENT"]
        assert bool(current) == (seq < len(self.runner.items)), (seq, len(self.runner.items), replies)

    # -- time ---------------------------------------------------------------------------------------
    @rule(dt=st.sampled_from([0.1, 0.5, 1.01, 2.0, 6.0]) | st.floats(0.0, 10.0))
    def tick(self, dt):
        """Time passes: re-requests, then a cancellation, go to the station uploading, on its link."""
        self.now += dt
        before = {p: len(link.sent) for p, link in self.links.items()}
        in_force = keys(self.runner.items)
        self.service.poll(self.now, None)
        assert keys(self.runner.items) == in_force, "a timeout changed the mission in force"
        for p, link in self.links.items():
            for m in link.sent[before[p]:]:
                if m.get_type() not in MISSION_KINDS - {"MISSION_CURRENT"}:   # telemetry's is for all
                    continue
                assert (m.target_system, m.target_component) == p, \
                    f"{m.get_type()} for {(m.target_system, m.target_component)} sent on the link of {p}"
                if m.get_type() == "MISSION_ACK":
                    assert m.type == M.MAV_MISSION_OPERATION_CANCELLED, m
                    note("upload cancelled by timeout")
                elif m.get_type() == "MISSION_REQUEST_INT":
                    self.requested[p] = m.seq

    @rule(polls=st.integers(2, 8))
    def silence(self, polls):
        """Neither station answers for a while: the retries run out and the upload is cancelled."""
        for _ in range(polls):
            self.tick(1.01)

    # -- always --------------------------------------------------------------------------------------
    @invariant()
    def the_mission_in_force_is_one_everywhere(self):
        if self.runner is None:
            return
        assert keys(self.runner.items) == self.mission_now
        assert keys(self.runner.protocol.mission) == self.mission_now
        if self.store.path.exists():
            assert keys(read_mission(self.store.path)) == self.mission_now, "the file on disk is the mission in force"
        else:
            assert self.mission_now == ()


TwoStations.TestCase.settings = budget(ci=60, stateful_step_count=40)
TestFuzzMissionProtocolTwoStations = TwoStations.TestCase



def replay(previous: bool, *steps) -> None:
    """Run one minimised case of the machine above, step by step, with its checks."""
    state = TwoStations()
    try:
        state.start(previous=previous)
        for name, kwargs in steps:
            getattr(state, name)(**kwargs)
            state.the_mission_in_force_is_one_everywhere()
    finally:
        state.teardown()


def test_regression_a_timeout_re_request_goes_to_the_uploading_station_link():
    """Found by the machine: A uploads on its link, B's CLEAR_ALL is refused on B's link, then
    A's item times out: the re-request must go on A's link, not on the link that spoke last."""
    replay(False, ("count", dict(peer=A, which=0, n=1, mission_type=0, to=(1, 1))),
           ("clear", dict(peer=B, mission_type=0)), ("tick", dict(dt=1.0)))


def test_regression_a_repeated_final_ack_is_not_accepted_once_the_mission_changed():
    """Found by the machine: A's one-item upload is accepted, then the mission is cleared, then A
    re-sends its last item (as a station does whose final ACK was lost): the vehicle must not
    answer ACCEPTED for a mission no longer in force."""
    replay(False, ("count", dict(peer=A, which=0, n=1, mission_type=0, to=(1, 1))), ("answer", dict(peer=A)),
           ("clear", dict(peer=A, mission_type=0)), ("answer", dict(peer=A)))


def test_regression_a_new_upload_forgets_the_repeated_final_ack_of_the_previous_one():
    """Found by the campaign: B's one-item upload is accepted; B starts another (a different
    mission), which times out and is cancelled; B's late item 0 of the new mission must not be
    answered ACCEPTED as if it re-sent the last item of the first upload: the mission in force
    is not the one B now thinks it uploaded."""
    replay(False, ("upload", dict(peer=B, which=0, n=1, upto=10)),
           ("count", dict(peer=B, which=1, n=1, mission_type=0, to=(1, 1))),
           ("silence", dict(polls=6)), ("answer", dict(peer=B)))


def test_regression_a_refused_count_forgets_the_repeated_final_ack_too():
    """Found by the campaign: after B's accepted one-item upload, B's MISSION_COUNT 501 is refused
    (NO_SPACE); B's item 0 then must not be answered ACCEPTED (for a transfer of 501 items)."""
    replay(False, ("upload", dict(peer=B, which=0, n=1, upto=10)),
           ("count", dict(peer=B, which=0, n=501, mission_type=0, to=(1, 1))), ("answer", dict(peer=B)))


def test_regression_a_broadcast_count_is_a_transfer_like_one_addressed_to_us():
    """The campaign's false alarm, kept so the model stays right: a MISSION_COUNT to (0, 0) is
    for us (broadcast), so the station's item 0 after it belongs to that one-item transfer."""
    replay(False, ("count", dict(peer=B, which=0, n=501, mission_type=0, to=(1, 1))),
           ("count", dict(peer=B, which=0, n=1, mission_type=0, to=(0, 0))), ("answer", dict(peer=B)))
