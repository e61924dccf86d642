"""The operating system's real-time calls (Linux), in one place: each says what it did,
in words for the start-up log, and none raises where the permission is missing.

- :func:`request_fifo`: SCHED_FIFO at a priority for the calling thread (the threads it
  starts inherit it), where permitted (root or CAP_SYS_NICE);
- :func:`set_niceness`: the process's niceness, to an absolute value;
- :func:`process_scheduling`: SCHED_FIFO where asked and permitted, else a niceness
  (a process whose threads are not the loop, but must stay ahead of the booth's load);
- :func:`hold_cpu_wake_latency`: the CPUs kept in idle states that wake fast (PM QoS)
  for as long as a descriptor stays open.

Standard library only: the bottom of the stack, for the station's loop, its server
process, the virtual target and the fault relay alike.
"""

from __future__ import annotations

import os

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
