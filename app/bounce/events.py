"""What the bouncer reports (:attr:`BouncerOutput.events <app.bounce.bouncer.BouncerOutput>`),
in the order it happens at each contact:

- :class:`~app.bounce.impacts.ImpactStart`, the detector's: a contact began;
- :class:`Apex`: the apex of the flight that just ended, from its flight time;
- :class:`~app.bounce.impacts.Impact`, the detector's: the contact is over;
- :class:`BounceEstimate`: this bounce's estimates and the plan decided for the next;
- :class:`Lost`: no contact where one was expected, or the ball no longer rises.

:data:`BouncerEvent` is their union: a consumer dispatches on these types.
"""

from __future__ import annotations

from dataclasses import dataclass

from app.bounce.impacts import Impact, ImpactStart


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
