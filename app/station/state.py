"""The station's operator state machine as data: its states, the operator's actions, which
action each state accepts, and the requests and answers that carry them to the loop.

States::

    idle --arm--> armed --drop--> bouncing --lost--> lost  --reset--> idle
                    |  (robot: first impact)   \\--stop--> stopped --reset--> idle
                    \\--stop--> stopped
    any --fault(error)--> fault --reset--> idle   (while starting: shown only, see startup)
    any --estop (operator or fault severity "estop")--> estop --reset--> idle

:class:`app.station.runtime.StationRuntime` applies the transitions in its loop thread.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

from app.plant import Fault

Mode = Literal["1d", "2d"]


class StationState(enum.StrEnum):
    IDLE = "idle"
    ARMED = "armed"
    BOUNCING = "bouncing"
    LOST = "lost"
    STOPPED = "stopped"
    FAULT = "fault"
    ESTOP = "estop"


class Action(enum.StrEnum):
    ARM = "arm"
    DROP = "drop"
    STOP = "stop"
    ESTOP = "estop"
    RESET = "reset"
    SETTINGS = "settings"


ALLOWED: dict[StationState, frozenset[Action]] = {
    StationState.IDLE: frozenset({Action.ARM, Action.ESTOP, Action.SETTINGS}),
    StationState.ARMED: frozenset({Action.DROP, Action.STOP, Action.ESTOP, Action.SETTINGS}),
    StationState.BOUNCING: frozenset({Action.STOP, Action.ESTOP, Action.SETTINGS}),
    StationState.LOST: frozenset({Action.RESET, Action.ESTOP, Action.SETTINGS}),
    StationState.STOPPED: frozenset({Action.RESET, Action.ESTOP, Action.SETTINGS}),
    StationState.FAULT: frozenset({Action.RESET, Action.ESTOP, Action.SETTINGS}),
    StationState.ESTOP: frozenset({Action.RESET, Action.ESTOP, Action.SETTINGS}),
}
"""Which operator action each state accepts. ``settings`` is further restricted:
mode and drop height change only in ``idle`` (the reference height at any time)."""


@dataclass(frozen=True, slots=True)
class OperatorSettings:
    mode: Mode = "1d"
    drop_height: float = 0.5
    reference_height: float = 0.5
    x_target: float = 0.0


@dataclass(frozen=True, slots=True)
class Request:
    action: Action
    settings: OperatorSettings | None = None
    operator: bool = True
    """False for the station's own attract mode."""


@dataclass(frozen=True, slots=True)
class Outcome:
    accepted: bool
    state: StationState
    reason: str = ""
    unavailable: bool = False
    """Refused by the plant or the robot (a reset that did not take), not by the state
    machine: the API answers 503 instead of 409."""


def allowed_actions(state: StationState) -> Sequence[str]:
    return sorted(str(a) for a in ALLOWED[state])


class FaultBook:
    """The faults the operator sees: errors and e-stops latched (``latched``, by code)
    until a reset; info and warnings (notes) shown while they recur and for
    ``hold_ticks`` after they last did."""

    def __init__(self, hold_ticks: int) -> None:
        self.latched: dict[str, Fault] = {}
        self._notes: dict[str, tuple[Fault, int]] = {}  # code -> (fault, tick last seen)
        self._hold = hold_ticks

    def note(self, f: Fault, tick: int) -> bool:
        """Note ``f`` as seen at ``tick``; True if it was not shown before."""
        new = f.code not in self._notes
        self._notes[f.code] = (f, tick)
        return new

    def shown(self, tick: int) -> tuple[Fault, ...]:
        """What to show at ``tick``: the latched faults, then the notes still held."""
        if self._notes:
            old = [c for c, (_, k) in self._notes.items() if tick - k > self._hold]
            for c in old:
                del self._notes[c]
        return tuple(self.latched.values()) + tuple(
            f for c, (f, _) in self._notes.items() if c not in self.latched
        )
