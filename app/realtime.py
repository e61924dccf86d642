"""The operating system's real-time calls (Linux), in one place: each says what it did,
in words for the start-up log, and none raises where the permission is missing.

- :func:`request_fifo`: SCHED_FIFO at a priority for the calling thread (the threads it
  starts inherit it), where permitted (root or CAP_SYS_NICE);
- :func:`set_niceness`: the process's niceness, to an absolute value;
- :func:`process_scheduling`: SCHED_FIFO where asked and permitted, else a niceness
  (a process whose threads are not the loop, but must stay ahead of the booth's load);
- :func:`hold_cpu_wake_latency`: the CPUs kept in idle states that wake fast (PM QoS)
  for as long as a descriptor stays open;
- :func:`lock_memory`: the process's pages locked in RAM (``mlockall``), where permitted;
- :func:`quiet_collector` and :class:`ChosenCollections`: Python's cyclic garbage
  collector out of the loop's ticks (frozen start-up objects, automatic collections
  off), collecting only at moments the loop chooses.

Standard library only: the bottom of the stack, for the station's loop, its server
process, the virtual target and the fault relay alike.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import gc
import os
import resource
import time

CPU_LATENCY_DEVICE = "/dev/cpu_dma_latency"


def request_fifo(priority: int | None, *, reset_on_fork: bool = False) -> tuple[bool, str]:
    """Ask SCHED_FIFO at ``priority`` (1..99) for the calling thread. Returns (granted,
    what was done). Not asked (None, 0) or not permitted: the normal scheduler stays.

    Threads it starts inherit the policy; with ``reset_on_fork`` the processes it starts
    do not (SCHED_RESET_ON_FORK), without it they do."""
    if not priority:
        return False, "normal (no real-time priority asked)"
    try:
        policy = os.SCHED_FIFO | (os.SCHED_RESET_ON_FORK if reset_on_fork else 0)
        os.sched_setscheduler(0, policy, os.sched_param(int(priority)))
    except (AttributeError, OSError, ValueError) as exc:
        return False, f"normal (SCHED_FIFO not permitted: {exc})"
    return True, f"SCHED_FIFO priority {int(priority)}"


def set_niceness(nice: int) -> str:
    """Set the process's niceness to ``nice`` (-20..19); raising it needs no permission,
    lowering it does. Returns the niceness it has now, and why not ``nice`` if not."""
    try:
        os.nice(nice - os.nice(0))
        return f"niceness {os.nice(0)}"
    except PermissionError:
        return f"niceness {os.nice(0)} (lowering to {nice} not permitted)"


def process_scheduling(fifo_priority: int | None, nice: int) -> str:
    """SCHED_FIFO at ``fifo_priority`` if given and permitted (inherited by the process's
    threads and by the processes it starts), else the niceness ``nice``; ``nice`` 0
    leaves the niceness as it is. Returns what was done."""
    if fifo_priority:
        granted, how = request_fifo(fifo_priority)
        if granted:
            return how
    if nice == 0:
        return "niceness 0"
    return set_niceness(nice)


def hold_cpu_wake_latency(us: int, device: str = CPU_LATENCY_DEVICE) -> tuple[int | None, str]:
    """Ask the kernel (PM QoS, ``device``) to keep every CPU in idle states that wake
    within ``us`` microseconds, for as long as the returned descriptor stays open; 0
    means the polling idle state. Returns (descriptor or None, what was done).

    Why: with the booth's browser running, a loop whose CPU had halted woke late (the
    periods over 1.2 ms were 1.4 % of them) and ran its ticks 2x slower; with the CPUs
    polling, 0.2 % (``python -m benchmarks.station_loop``). Costs power while idle."""
    try:
        fd = os.open(device, os.O_WRONLY)
    except OSError as exc:
        return None, f"CPU idle states as the OS sets them ({device}: {exc.strerror})"
    try:
        os.write(fd, us.to_bytes(4, "little", signed=True))
    except OSError as exc:
        os.close(fd)
        return None, f"CPU idle states as the OS sets them ({device}: {exc.strerror})"
    return fd, f"CPUs held in idle states waking within {us} us"


MCL_CURRENT = 1
MCL_FUTURE = 2


def lock_memory() -> tuple[bool, str]:
    """Lock every page of the process, present and future, in RAM (``mlockall``), so that
    no tick waits for a page to come back from swap or to be faulted in again after the
    kernel reclaimed it. Needs CAP_IPC_LOCK (root) or a large enough RLIMIT_MEMLOCK.
    Returns (locked, what was done, or why not)."""
    soft, _hard = resource.getrlimit(resource.RLIMIT_MEMLOCK)
    libc_name = ctypes.util.find_library("c")
    if libc_name is None:
        return False, "memory not locked (no C library found for mlockall)"
    libc = ctypes.CDLL(libc_name, use_errno=True)
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
        return True, "memory locked (mlockall current and future)"
    err = ctypes.get_errno()
    limit = "unlimited" if soft == resource.RLIM_INFINITY else f"{soft // 1024} kB"
    why = {
        errno.EPERM: "not permitted: needs CAP_IPC_LOCK",
        errno.ENOMEM: f"RLIMIT_MEMLOCK {limit} is smaller than the process",
    }.get(err, os.strerror(err))
    return False, f"memory not locked (mlockall: {why}; RLIMIT_MEMLOCK {limit})"


def quiet_collector() -> str:
    """Collect once, freeze everything that exists (start-up objects are never scanned
    again) and turn automatic collections off: none starts inside a tick. The loop
    process's ticks make no reference cycles (``tests/test_station_memory.py``), so its
    memory is freed by reference counting alone; :class:`ChosenCollections` collects
    the rare cycle at a moment the loop chooses. Returns what was done."""
    gc.collect()
    gc.freeze()
    gc.disable()
    return f"collector off ({gc.get_freeze_count()} start-up objects frozen)"


class ChosenCollections:
    """A full collection at most every ``every_s`` seconds, only when the loop asks
    (:meth:`maybe`: a tick with nothing at stake, e.g. the station idle). Counts the
    collections, the objects they found and the longest one."""

    def __init__(self, every_s: float = 60.0) -> None:
        self.every_ns = int(every_s * 1e9)
        self.next_ns = time.monotonic_ns() + self.every_ns
        self.count = 0
        self.found = 0
        self.longest_ns = 0

    def maybe(self) -> None:
        now = time.monotonic_ns()
        if now < self.next_ns:
            return
        self.found += gc.collect()
        took = time.monotonic_ns() - now
        self.count += 1
        self.longest_ns = max(self.longest_ns, took)
        self.next_ns = now + took + self.every_ns

    def describe(self) -> str:
        return (
            f"{self.count} chosen collections (longest {self.longest_ns / 1e6:.2f} ms, "
            f"{self.found} unreachable objects found)"
        )
