"""What the bouncer reports (:attr:`BouncerOutput.events <app.bounce.bouncer.BouncerOutput>`),
in the order it happens at each contact:

- :class:`ImpactStart`, the impact detector's (``app.bounce.impacts``): a contact began;
- :class:`Apex`: the apex of the flight that just ended, from its flight time;
- :class:`Impact`, the impact detector's: the contact is over, its measurements;
- :class:`BounceEstimate`: this bounce's estimates and the plan decided for the next;
- :class:`Lost`: no contact where one was expected, or the ball no longer rises.

:data:`BouncerEvent` is their union: a consumer dispatches on these types.
"""

from __future__ import annotations

from dataclasses import dataclass

from app.plant import FloatArray


@dataclass(frozen=True, slots=True)
class ImpactStart:
    """The force crossed the threshold: a contact began at ``t_start``."""

    t_start: float
    pose: FloatArray  # (6,) platform pose at the contact start
    twist: FloatArray  # (6,)
    baseline: float  # force baseline subtracted, N
    merged: bool  # the second half of a merged pair (no flight before it)


@dataclass(frozen=True, slots=True)
class Impact:
    """A completed contact: the measurements of thesis section 3.4."""

    t_start: float
    t_end: float
    impulse: float  # padded Σ (F - baseline) h, N s (measured, before any gain correction)
    impulse_moment: float  # ∫ (t_end - t) (F - baseline) dt, N s²
    peak: float  # N, baseline removed
    location: tuple[float, float]  # (x, y) of the contact on the platform, m
    pose_start: FloatArray
    twist_start: FloatArray
    pose_end: FloatArray
    twist_end: FloatArray
    merged: bool
    baseline: float
    impulse_xy: tuple[float, float] = (0.0, 0.0)  # padded Σ of the ball's Fx, Fy times h
    impulse_moment_xy: tuple[float, float] = (0.0, 0.0)  # ∫ (t_end - t) F_x,y dt
    force_sum: tuple[float, float, float] = (0.0, 0.0, 1.0)  # Σ ball force over threshold
    moment_sum: tuple[float, float, float] = (0.0, 0.0, 0.0)  # Σ (Mx, My, Mz) over it
    tilt_mean: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Force-weighted platform rotation vector over the contact (``app.bounce.impacts``)."""

    @property
    def duration(self) -> float:
        """``T = t_end - t_start``, the time base of the gravity term."""
        return self.t_end - self.t_start


@dataclass(frozen=True, slots=True)
class BounceEstimate:
    """The estimates of one bounce, emitted when its plan is decided (thesis fig. 3.5).

    ``index`` 0 is the first contact after a drop. ``v_i`` (backward, fused), ``v_o``
    (forward), and the prediction for the NEXT bounce: ``v_i_pred`` and ``dt_pred``
    (flight time from ``t_o`` to the arrival at neutral)."""

    index: int
    t_i: float
    t_o: float
    v_i: float
    v_i_meas: float
    v_o: float
    v_i_pred: float
    dt_pred: float
    t_hit_pred: float
    apex_pred: float
    e: float
    e_meas: float
    v_ref: float
    v_p_contact: float
    v_p_wanted: float
    v_p_commanded: float
    saturated: bool
    feasible: bool
    reason: str
    impulse: float
    dp: float
    z_o: float
    merged: bool
    # sideways bouncing (2D/3D; zeros in 1D)
    v_i_vec: tuple[float, float, float] = (0.0, 0.0, 0.0)
    v_o_vec: tuple[float, float, float] = (0.0, 0.0, 0.0)
    v_i_pred_vec: tuple[float, float, float] = (0.0, 0.0, 0.0)
    landed: tuple[float, float] = (0.0, 0.0)  # where this contact was (ball centre, x y)
    landing_pred: tuple[float, float] = (0.0, 0.0)  # where the next will be
    target: tuple[float, float] = (0.0, 0.0)
    """Where the next landing was aimed (chosen at the previous contact; before any aim,
    the predicted landing): compare it with the next contact's location."""
    target_after: tuple[float, float] = (0.0, 0.0)
    """The aim chosen now, for the landing after the next (the next contact's tilt)."""
    tilt: tuple[float, float] = (0.0, 0.0)  # commanded (rx, ry) at the next impact
    tilt_seen: tuple[float, float] = (0.0, 0.0)
    """The tilt this contact's impulse saw (force-weighted, ``Impact.tilt_mean``)."""
    tilt_deflection: tuple[float, float] = (0.0, 0.0)
    """The deflection expected at the next impact (``tilt`` is the wanted tilt less it)."""
    tilt_clipped: bool = False


@dataclass(frozen=True, slots=True)
class Apex:
    """Apex of the flight that just ended, from its flight time (backward estimate)."""

    t: float
    apex: float
    reference: float


@dataclass(frozen=True, slots=True)
class Lost:
    """No contact where one was expected; the platform returns to neutral."""

    t: float
    reason: str


BouncerEvent = ImpactStart | Apex | Impact | BounceEstimate | Lost
"""Every event the bouncer emits."""
