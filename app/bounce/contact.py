"""What the impact detector (:mod:`app.bounce.impacts`) keeps of a contact while it lasts:
its samples read a chunk at a time as Python floats (:class:`ContactChunk`) and the
running sums of its impulse, moments and tilt (:class:`ContactSums`), from which the
detector's :class:`~app.bounce.events.Impact` follows when the contact ends."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from app.plant import FloatArray, PlatformStates

CHUNK = 32  # contact samples converted to floats at a time (a contact: ~20 plus the pad)

Rot = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class ContactChunk:
    """Samples ``a..b-1`` of a batch as the contact loop reads them: the signal rows as
    Python floats, and per sample what the accumulator may keep, computed in one go.
    The arrays are private to the chunk and never written (the accumulator keeps rows of
    them)."""

    sig: FloatArray  # (m, 7) signal rows: t, F, Mx, My, Fx, Fy, Mz (see signal_rows)
    rows: list[list[float]]  # the same as floats
    i0: int  # batch index of rows[0]
    end_pose: FloatArray  # pose + twist * off1: the pose at a contact end
    next_pose: FloatArray  # pose + twist * off0: the pose at a split second contact's start
    twist: FloatArray  # a copy of the twist rows
    rot: list[list[float]]  # rotation vector at each sample's impulse centre, θ + ω c

    @staticmethod
    def of(
        states: PlatformStates, sig: FloatArray, a: int, off0: float, off1: float, c: float
    ) -> ContactChunk:
        """The chunk of the samples from ``a`` whose signal rows are ``sig``."""
        b = a + len(sig)
        pose = states.pose[a:b]
        twist = states.twist[a:b].copy()
        return ContactChunk(
            sig=sig,
            rows=sig.tolist(),
            i0=a,
            end_pose=pose + twist * off1,
            next_pose=pose + twist * off0,
            twist=twist,
            rot=(pose[:, 3:6] + twist[:, 3:6] * c).tolist(),
        )


@dataclass(slots=True)
class ContactSums:
    """Accumulators of the contact in progress (copied at the start of every step, so the
    states a step was given stay as they were)."""

    t_first: float  # first sample over the threshold (reference of s_ft)
    t_last: float  # last sample over the threshold
    t_on0: float  # first sample of the contact over the onset level
    t_on1: float  # last sample over the onset level
    baseline: tuple[float, ...]  # (6,) F, Mx, My, Fx, Fy, Mz
    onset: float = 0.0  # this contact's onset level (raised above the noise), N
    s_f: float = 0.0  # Σ f over every sample of the contact, pads included
    s_ft: float = 0.0  # Σ f (t - t_first)
    a_f: float = 0.0  # Σ f over the samples above the threshold
    a_mx: float = 0.0
    a_my: float = 0.0
    # sideways (2D/3D): the ball's horizontal force, padded sums and first moments, and the
    # above-threshold sums of the horizontal force and of Mz (for the location on a tilt)
    s_fx: float = 0.0
    s_fy: float = 0.0
    s_fxt: float = 0.0
    s_fyt: float = 0.0
    a_fx: float = 0.0
    a_fy: float = 0.0
    a_mz: float = 0.0
    a_rot: Rot = (0.0, 0.0, 0.0)  # Σ f θ, threshold on
    peak: float = 0.0
    pose_start: FloatArray = field(default_factory=lambda: np.zeros(6))
    twist_start: FloatArray = field(default_factory=lambda: np.zeros(6))
    pose_end: FloatArray = field(default_factory=lambda: np.zeros(6))
    twist_end: FloatArray = field(default_factory=lambda: np.zeros(6))
    merged: bool = False
    tail: int = 0
    # double-peak tracking: the lowest point after the peak, and the sums up to it
    valley: float = math.inf
    valley_snap: tuple[float, ...] = ()
    valley_rot: Rot = (0.0, 0.0, 0.0)
    valley_pose: FloatArray | None = None
    valley_twist: FloatArray | None = None
    next_pose: FloatArray | None = None
    next_twist: FloatArray | None = None
    after_valley_max: float = 0.0
    want_next: bool = False
