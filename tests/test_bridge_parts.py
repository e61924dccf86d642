"""The bridge client's parts one at a time, with fixed inputs: link accounting
(app.bridge.link), the command queue (app.bridge.commands), and the one source of the
bridge's defaults (app.bridge.config)."""

from __future__ import annotations

import dataclasses

import pytest

from app.bridge.commands import CommandQueue
from app.bridge.config import DEFAULTS, BridgeConfig, BridgeParams
from app.bridge.link import SENT_REMEMBERED, LinkAccount, LinkCounters
from app.bridge.protocol import Command, DropBall, Heartbeat, MsgType
from app.bridge.session import DROPS, PEER_SILENCE, Dropped, Opened
from app.bridge.target_config import TargetConfig

# ------------------------------------------------------------------ link accounting


@pytest.mark.parametrize("reason", DROPS)
def test_each_drop_reason_counts_in_its_own_counter(reason: str) -> None:
    c = LinkCounters()
    c.drop(reason)  # type: ignore[arg-type]
    grew = {k: v for k, v in dataclasses.asdict(c).items() if v}
    assert grew == {reason: 1}


def test_loss_and_reordering_from_how_far_each_datagram_moved_the_window() -> None:
    acc = LinkAccount()
    hb = Heartbeat(0.0)
    for seq, advance in ((1, 1), (2, 1), (5, 3), (4, 0), (6, 1)):  # 3 lost, 4 came late
        acc.opened(Opened(seq, hb, advance))
    c = acc.counters
    assert (c.received, c.expected, c.reordered) == (5, 6, 1)
    assert c.lost == 1  # 3 never came; 4 did, out of order


def test_a_round_trip_less_the_targets_hold_time() -> None:
    acc = LinkAccount()
    acc.sent(7, 1_000_000_000)
    assert acc.counters.datagrams_out == 1
    # back 3 ms after it left, of which the target held it 1 ms
    acc.acknowledged(7, 1_003_000_000, target_time=5.001, ack_time=5.0)
    assert acc.rtt_min == pytest.approx(0.002) and acc.latency == pytest.approx(0.001)
    acc.acknowledged(7, 1_009_000_000, target_time=5.001, ack_time=5.0)  # taken once only
    assert acc.rtt_min == pytest.approx(0.002)


def test_a_new_session_forgets_the_old_ones_departures() -> None:
    acc = LinkAccount()
    acc.sent(1, 0)
    acc.new_session()
    acc.acknowledged(1, 2_000_000, 0.0, 0.0)
    assert acc.latency is None


def test_only_the_last_departures_are_remembered() -> None:
    acc = LinkAccount()
    for seq in range(SENT_REMEMBERED + 1):
        acc.sent(seq, seq)
    acc.acknowledged(0, 10**9, 0.0, 0.0)
    assert acc.latency is None  # the first is forgotten
    acc.acknowledged(1, 10**9, 0.0, 0.0)
    assert acc.latency is not None


def test_a_run_of_unauthenticated_datagrams_is_a_warning_a_few_are_not() -> None:
    acc = LinkAccount()
    for i in range(5):
        acc.dropped(Dropped("unauthenticated"), 0.01 * i)
    assert acc.faults(0.05) == []
    for i in range(30):
        acc.dropped(Dropped("replayed"), 0.1 + 0.01 * i)
    (f,) = acc.faults(0.4)
    assert f.code == "link.unauthenticated" and f.severity == "warning"
    assert acc.faults(5.0) == []  # the run is over
    acc.dropped(Dropped("duplicates"), 5.0)  # counted, never a warning
    assert acc.faults(5.0) == [] and acc.counters.duplicates == 1


def test_batch_jitter_follows_rfc_3550() -> None:
    acc = LinkAccount()
    acc.batch_arrived(0, 0.0)
    acc.batch_arrived(1_016_000, 0.001)  # 16 us later than its spacing
    assert acc.jitter == pytest.approx(16e-6 / 16)
    acc.restarted()
    acc.batch_arrived(5_000_000_000, 0.0)  # no interarrival across a restart
    assert acc.jitter == pytest.approx(16e-6 / 16)


# -------------------------------------------------------------------- command queue


def _enable(cmd_id: int) -> Command:
    return Command(MsgType.ENABLE, cmd_id, 0.0)


def test_the_head_is_resent_every_retry_until_acknowledged() -> None:
    q = CommandQueue(retry=0.02, tries=3)
    q.push(_enable(1))
    q.push(DropBall(2, 0.0, 0.5))
    assert q.due(0.0) == (_enable(1), [])
    assert q.due(0.01) == (None, [])  # not yet
    assert q.due(0.02) == (_enable(1), [])
    assert q.acknowledge(2) is None and len(q) == 2  # only the head's id counts
    assert q.acknowledge(1) == _enable(1)
    assert q.due(0.021) == (DropBall(2, 0.0, 0.5), [])
    assert q.waiting(2) and not q.waiting(1)


def test_an_unacknowledged_command_is_given_up_with_a_fault_and_the_next_sent() -> None:
    q = CommandQueue(retry=0.02, tries=2)
    q.push(Command(MsgType.RESET, 1, 0.0))
    q.push(DropBall(2, 0.0, 0.5))
    assert q.due(0.0)[0] is not None and q.due(0.025)[0] is not None
    msg, faults = q.due(0.05)
    assert msg == DropBall(2, 0.0, 0.5)
    assert [(f.code, f.message, f.severity) for f in faults] == [
        ("bridge.command", "the target did not acknowledge RESET", "error")
    ]
    assert q.due(0.075)[0] == DropBall(2, 0.0, 0.5)
    msg, faults = q.due(0.1)
    assert msg is None and len(q) == 0
    assert [f.message for f in faults] == ["the target did not acknowledge DROP_BALL"]


def test_command_ids_count_from_one_and_wrap_before_two_to_the_32() -> None:
    q = CommandQueue(retry=0.02, tries=1)
    assert [q.number() for _ in range(3)] == [1, 2, 3]
    q._id = 0xFFFFFFFF - 1
    assert [q.number(), q.number(), q.number()] == [0xFFFFFFFF, 1, 2]


def test_a_full_queue_forgets_its_oldest_command() -> None:
    q = CommandQueue(retry=0.02, tries=1, capacity=2)
    for i in (1, 2, 3):
        q.push(_enable(i))
    assert len(q) == 2 and not q.waiting(1) and q.waiting(3)


# ------------------------------------------------------------------------ defaults


def test_the_bridge_parameters_take_their_defaults_from_the_one_config() -> None:
    shared = {f.name for f in dataclasses.fields(BridgeConfig)} & set(BridgeParams.model_fields)
    assert shared == {"watchdog", "window", "hello_timeout"}
    params = BridgeParams(target="127.0.0.1:9")
    for name in shared:
        assert getattr(params, name) == getattr(DEFAULTS, name) == getattr(BridgeConfig(), name)


def test_the_targets_peer_silence_is_the_sessions_rule() -> None:
    assert TargetConfig().peer_silence == PEER_SILENCE
