"""The plant contract: what the station exchanges with a simulator or the real T-Flex.

One contract for every plant (the thesis's lumped MuJoCo models, the MuJoCo hexapod, the
UDP bridge to the robot's real-time target):

- ``Plant.read()`` returns a :class:`SampleBatch`: every sample since the previous read,
  as arrays (one row a sample). A real-time plant returns what has arrived (often one
  sample, sometimes a few); a simulator returns one control tick when paced, or, in
  lookahead mode (headless), many ticks computed ahead in C under the current setpoints.
- ``Plant.command(horizon)`` sends a :class:`SetpointHorizon`: time-tagged platform
  poses. It replaces every setpoint at or after ``horizon.t[0]``; between setpoints the
  plant interpolates linearly, after the last one it holds the last pose. A simulator
  that has already computed samples past ``horizon.t[0] - tick`` (lookahead) discards
  them and resumes from there, so a headless run sees exactly what a paced run sees.
- Faults are data: every batch carries the plant's :class:`Fault` list. Nothing in the
  loop is raised through; a plant that cannot deliver returns an empty batch with a fault.

Frames and units (SI, radians):
- Platform pose ``[x, y, z, rx, ry, rz]`` of the platform's top surface centre relative
  to its neutral pose; ``rx, ry, rz`` a rotation vector (small angles: tilts about x, y).
- Heights seen by the operator (drop height, reference height, apex) are of the ball's
  lowest point above the platform surface at neutral, which is the ball centre's height
  above its centre when touching the neutral platform.
- ``sensing`` says what ``q`` and ``tau`` are:
  ``"wrench"``: ``q`` is the measured platform pose (6), ``qd`` its twist (6), ``tau``
  the measured contact wrench on the platform ``[Fx, Fy, Fz, Mx, My, Mz]`` about the
  surface centre (the thesis's simulated force sensor);
  ``"joint"``: ``q``, ``qd``, ``tau`` are the six actuators' angles, rates and torques
  (encoders and torque feedback), mapped to pose and wrench through ``app.tflex``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

POSE_AXES: tuple[str, ...] = ("x", "y", "z", "rx", "ry", "rz")
WRENCH_AXES: tuple[str, ...] = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")

Severity = Literal["info", "warning", "error", "estop"]
SensorKind = Literal["wrench", "joint"]
"""What a plant's samples measure (``PlantSpec.sensing``, module docstring)."""


@dataclass(frozen=True, slots=True)
class Fault:
    """A condition the plant or a guard reports. ``code`` is stable (e.g. ``watchdog``,
    ``limit.stroke``, ``bridge.version``); ``message`` is for people."""

    code: str
    message: str
    severity: Severity = "error"


@dataclass(frozen=True, slots=True)
class PlatformLimits:
    """The robot's limits, enforced where a setpoint leaves the station.

    ``stroke`` bounds ``|x|, |y|, |z|`` of the pose (m) together; ``stroke_single``
    allows more along one axis while the other two stay within a tenth of their stroke
    (T-Flex: 100 mm along one axis, 50 mm in x, y, z together). ``tilt`` bounds the
    rotation-vector norm (rad). ``velocity`` (m/s) and ``acceleration`` (m/s^2) bound each
    translational axis; ``angular_velocity`` (rad/s) and ``angular_acceleration``
    (rad/s^2) each component of the rotation vector's rate; ``inf``: the plant names no
    such limit (the thesis's lumped models prescribe the plate's tilt directly).
    """

    stroke: tuple[float, float, float]
    tilt: float
    velocity: float
    acceleration: float
    stroke_single: float | None = None
    angular_velocity: float = math.inf
    angular_acceleration: float = math.inf


@dataclass(frozen=True, slots=True)
class PlantSpec:
    """What a plant is. ``tick`` is the sample period (s). ``dofs`` lists the pose axes
    the plant can move (the lumped 1D plant moves only ``z``)."""

    name: str
    tick: float
    sensing: SensorKind
    limits: PlatformLimits
    dofs: tuple[str, ...] = POSE_AXES
    can_drop_ball: bool = False
    lookahead: bool = False
    horizon: float | None = None
    """How much of a plan to send per command (s); ``None``: the whole plan at once."""


@dataclass(frozen=True, slots=True)
class Truth:
    """Simulated ground truth aligned with a batch's samples; used only for scoring."""

    ball_pos: FloatArray  # (n, 3) ball centre relative to its contact point at neutral
    ball_vel: FloatArray  # (n, 3)
    contact_force: FloatArray  # (n,) true normal force between ball and platform, N
    platform_pose: FloatArray  # (n, 6) true platform pose


@dataclass(frozen=True, slots=True)
class SampleBatch:
    """Samples in time order; row k of every array is sample k."""

    t: FloatArray  # (n,) plant time, s
    q: FloatArray  # (n, 6)
    qd: FloatArray  # (n, 6)
    tau: FloatArray  # (n, 6)
    faults: tuple[Fault, ...] = ()
    truth: Truth | None = None

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def head(self, n: int) -> SampleBatch:
        """The first ``n`` samples (a loop that issues a plan mid-batch keeps these)."""
        tr = self.truth
        return SampleBatch(
            self.t[:n],
            self.q[:n],
            self.qd[:n],
            self.tau[:n],
            self.faults,
            None
            if tr is None
            else Truth(
                tr.ball_pos[:n], tr.ball_vel[:n], tr.contact_force[:n], tr.platform_pose[:n]
            ),
        )

    @staticmethod
    def concat(parts: list[SampleBatch]) -> SampleBatch:
        """Batches in time order joined into one (truth kept when every part has it)."""
        if not parts:
            return SampleBatch.empty()
        tr = [b.truth for b in parts if b.truth is not None]
        return SampleBatch(
            np.concatenate([b.t for b in parts]),
            np.vstack([b.q for b in parts]),
            np.vstack([b.qd for b in parts]),
            np.vstack([b.tau for b in parts]),
            tuple(f for b in parts for f in b.faults),
            None
            if len(tr) != len(parts)
            else Truth(
                np.vstack([x.ball_pos for x in tr]),
                np.vstack([x.ball_vel for x in tr]),
                np.concatenate([x.contact_force for x in tr]),
                np.vstack([x.platform_pose for x in tr]),
            ),
        )

    @staticmethod
    def empty(faults: tuple[Fault, ...] = ()) -> SampleBatch:
        z6 = np.zeros((0, 6))
        return SampleBatch(np.zeros(0), z6, z6.copy(), z6.copy(), faults)


@dataclass(frozen=True, slots=True)
class PlatformStates:
    """What the station knows of the platform after sensing, one row a sample: pose and
    twist from the encoders (through the kinematics), and the contact wrench that the
    ball exerts on the platform, estimated from the actuators (or measured directly)."""

    t: FloatArray  # (n,)
    pose: FloatArray  # (n, 6)
    twist: FloatArray  # (n, 6)
    wrench: FloatArray  # (n, 6) [Fx, Fy, Fz, Mx, My, Mz], moments about the surface centre

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass(frozen=True, slots=True)
class SetpointHorizon:
    """Time-tagged platform setpoints on the plant's clock."""

    t: FloatArray  # (n,) strictly increasing
    pose: FloatArray  # (n, 6)
    twist: FloatArray = field(default_factory=lambda: np.zeros((0, 6)))  # (n, 6) or empty

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def __post_init__(self) -> None:
        n = self.t.shape[0]
        if self.t.ndim != 1 or self.pose.shape != (n, 6):
            raise ValueError(f"setpoint horizon: t {self.t.shape} and pose {self.pose.shape}")
        if self.twist.shape not in ((n, 6), (0, 6)):
            raise ValueError(f"setpoint horizon: twist {self.twist.shape}, expected ({n}, 6)")
        if n > 1 and not (self.t[1:] > self.t[:-1]).all():
            raise ValueError("setpoint horizon: times must strictly increase")

    def slice(self, t_from: float, t_to: float) -> SetpointHorizon:
        """The setpoints with ``t_from <= t < t_to``."""
        i, j = np.searchsorted(self.t, [t_from, t_to])
        tw = self.twist[i:j] if len(self.twist) else self.twist
        return SetpointHorizon(self.t[i:j], self.pose[i:j], tw)


@runtime_checkable
class Plant(Protocol):
    """A simulator or the bridge to the robot; see the module docstring."""

    @property
    def spec(self) -> PlantSpec: ...

    def read(self, until: float | None = None) -> SampleBatch:
        """Samples since the previous read. ``until`` is a hint for a lookahead
        simulator: compute no further than this plant time (a real-time plant ignores
        it; a paced simulator advances one tick)."""
        ...

    def command(self, horizon: SetpointHorizon) -> None:
        """Replace the setpoints from ``horizon.t[0]`` on."""
        ...

    def drop_ball(self, height: float, x: float = 0.0, y: float = 0.0) -> bool:
        """Release the ball from ``height`` above the platform at neutral. Returns False
        on a plant where a person releases it (the real robot's tube pin)."""
        ...

    def reset(self) -> None:
        """Back to the start: platform at neutral, no ball, faults cleared."""
        ...

    def close(self) -> None: ...


@runtime_checkable
class PacedPlant(Protocol):
    """A plant whose :meth:`Plant.read` waits for its samples (the robot's, over the
    bridge): they are the loop's clock, so a loop on it does not sleep between ticks."""

    paces_loop: bool


@runtime_checkable
class LinkStats(Protocol):
    """A plant behind a link (the bridge) that counts its traffic: :meth:`stats` returns a
    dataclass of numbers (loss, latency, jitter, garbage and foreign datagrams...)."""

    def stats(self) -> object: ...
