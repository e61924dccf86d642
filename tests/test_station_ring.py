"""The loop process's frame ring, the snapshot's wire form and the CPU wake-up hold."""

from __future__ import annotations

import dataclasses
import os
import pickle
import subprocess
import sys
from pathlib import Path

import pytest

from app.plant import Fault
from app.realtime import hold_cpu_wake_latency
from app.station.ring import FrameRing
from app.station.state import OperatorSettings, StationState
from app.station.telemetry import Snapshot, snapshot_from_wire, snapshot_to_wire


def test_records_come_out_whole_and_in_order_across_the_wrap() -> None:
    ring = FrameRing.create(64)
    try:
        sent, got = [], []
        for i in range(40):  # 40 records of 9-20 bytes through 64 bytes: wraps often
            data = bytes([i]) * (9 + i % 12)
            assert ring.put(data)
            sent.append(data)
            if i % 2:
                got += ring.take()
        got += ring.take()
        assert got == sent
        assert ring.dropped == 0
    finally:
        ring.close()


def test_a_full_ring_drops_and_counts_and_never_blocks() -> None:
    ring = FrameRing.create(64)
    try:
        assert ring.put(b"a" * 24) and ring.put(b"b" * 24)  # 2 x (8 + 24) = 64 bytes
        assert not ring.put(b"c")
        assert ring.dropped == 1
        assert ring.take() == [b"a" * 24, b"b" * 24]
        assert ring.put(b"c")  # room again once read
        assert ring.take() == [b"c"]
        assert not ring.put(b"x" * 60)  # bigger than the ring: dropped, not wrapped onto itself
        assert ring.dropped == 2
    finally:
        ring.close()


def test_a_record_not_yet_all_visible_is_left_for_the_next_read() -> None:
    ring = FrameRing.create(256)
    try:
        ring.put(b"first")
        ring.put(b"second")
        i = 8 + 5 + 8  # the second record's bytes: after its header
        ring._data[i] ^= 0xFF  # as if its bytes had not arrived yet
        assert ring.take() == [b"first"]
        assert ring.take() == []
        ring._data[i] ^= 0xFF
        assert ring.take() == [b"second"]
    finally:
        ring.close()


def test_a_capacity_that_is_not_a_power_of_two_is_refused() -> None:
    with pytest.raises(ValueError, match="power of two, got 100"):
        FrameRing(0, 100)


def test_another_process_attached_by_descriptor_writes_what_this_one_reads() -> None:
    ring = FrameRing.create(1 << 12)
    try:
        code = (
            "import sys; from app.station.ring import FrameRing\n"
            "r = FrameRing.attach(int(sys.argv[1]))\n"
            "[r.put(f'frame {i}'.encode()) for i in range(100)]\n"
        )
        subprocess.run([sys.executable, "-c", code, str(ring.fd)], pass_fds=(ring.fd,), check=True)
        assert ring.take() == [f"frame {i}".encode() for i in range(100)]
    finally:
        ring.close()


def _full_snapshot() -> Snapshot:
    return Snapshot(
        seq=7,
        wall_time=1.5,
        plant_time=2.5,
        state=StationState.FAULT,
        settings=OperatorSettings("2d", 0.75, 0.6, 0.04),
        bounces=3,
        last_apexes=(0.5, 0.61),
        platform_pose=(0.0, 0.001, 0.002, 0.0, 0.01, 0.0),
        ball_position=(0.01, 0.0, 0.3),
        joints=(0.1,) * 6,
        ball_flight=(1.0, 0.02, 3.1),
        contact_force=12.5,
        faults=(Fault("limit.stroke", "z beyond stroke"), Fault("loop.late", "late", "warning")),
        attract=False,
        allowed=("reset",),
        awaiting_pin=True,
        link=(("loss", 0.01),),
    )


def test_the_snapshot_survives_its_wire_form_field_for_field() -> None:
    snap = _full_snapshot()
    wire = snapshot_to_wire(snap)
    assert len(wire) == len(dataclasses.fields(Snapshot))  # a new field needs a wire slot
    back = snapshot_from_wire(pickle.loads(pickle.dumps(wire)))
    assert back == snap
    assert back.state is StationState.FAULT and back.faults[1].severity == "warning"


def test_the_cpu_wake_up_hold_writes_a_32_bit_microsecond_value(tmp_path: Path) -> None:
    dev = tmp_path / "cpu_dma_latency"
    dev.write_bytes(b"")
    fd, how = hold_cpu_wake_latency(0, str(dev))
    assert fd is not None and "within 0 us" in how
    os.close(fd)
    assert dev.read_bytes() == b"\x00\x00\x00\x00"
    fd, how = hold_cpu_wake_latency(25, str(dev))
    assert fd is not None
    os.close(fd)
    assert int.from_bytes(dev.read_bytes()[:4], "little") == 25


def test_without_the_device_the_os_idle_states_stay_and_it_says_why(tmp_path: Path) -> None:
    fd, how = hold_cpu_wake_latency(0, str(tmp_path / "missing"))
    assert fd is None
    assert "as the OS sets them" in how and "missing" in how


def test_frames_leave_at_least_every_10_ms_whatever_the_loop_period() -> None:
    from app.station.process import PUBLISH_S, publish_every

    for period in (0.0005, 0.001, 0.002, 0.01, 0.02):
        every = publish_every(period)
        assert every >= 1
        # every tick of the hexapod simulator's 10 ms ticks (and of longer ones)
        assert every * period <= max(PUBLISH_S, period) + 1e-12
