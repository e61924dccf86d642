"""The station's command queue (pure bookkeeping: the caller sends, and hands in the time).

ENABLE, DISABLE, ESTOP, RESET and DROP_BALL go to the target one at a time, in order:
the head is sent, and sent again every ``retry`` until a batch acknowledges its id
(``cmd_ack``; a target applies an id once, so a command is idempotent), or given up
after ``tries`` sends (Fault ``bridge.command``). Ids count from 1, wrapping at 2**32.
"""

from __future__ import annotations

import math
from collections import deque

from app.bridge.protocol import Command, DropBall
from app.plant import Fault

Queued = Command | DropBall


class _Pending:
    __slots__ = ("msg", "sent", "tries")

    def __init__(self, msg: Queued) -> None:
        self.msg = msg
        self.sent = -math.inf
        self.tries = 0


class CommandQueue:
    """Commands waiting for the target's acknowledgement, the oldest first; beyond
    ``capacity`` the oldest is forgotten."""

    def __init__(self, retry: float, tries: int, capacity: int = 16) -> None:
        self.retry = retry
        self.tries = tries
        self._queue: deque[_Pending] = deque(maxlen=capacity)
        self._id = 0

    def __len__(self) -> int:
        return len(self._queue)

    def number(self) -> int:
        """The next command id (a command sent outside the queue takes one too)."""
        self._id = (self._id % 0xFFFFFFFF) + 1
        return self._id

    def push(self, msg: Queued) -> None:
        self._queue.append(_Pending(msg))

    def clear(self) -> None:
        self._queue.clear()

    def waiting(self, cmd_id: int) -> bool:
        """Command ``cmd_id`` is queued and not yet acknowledged."""
        return any(p.msg.cmd_id == cmd_id for p in self._queue)

    def acknowledge(self, cmd_ack: int) -> Queued | None:
        """A batch acknowledged ``cmd_ack``: the head, if that is its id, leaves the
        queue and is returned."""
        if self._queue and self._queue[0].msg.cmd_id == cmd_ack:
            return self._queue.popleft().msg
        return None

    def due(self, now: float) -> tuple[Queued | None, list[Fault]]:
        """The command to send now (the head, if its last send is ``retry`` ago), and a
        fault for each head given up on the way (sent ``tries`` times, unacknowledged)."""
        faults: list[Fault] = []
        while self._queue:
            head = self._queue[0]
            if now - head.sent < self.retry:
                break
            if head.tries >= self.tries:
                self._queue.popleft()
                name = "DROP_BALL" if isinstance(head.msg, DropBall) else head.msg.kind.name
                faults.append(
                    Fault("bridge.command", f"the target did not acknowledge {name}", "error")
                )
                continue
            head.sent, head.tries = now, head.tries + 1
            return head.msg, faults
        return None, faults
