"""The 1D control law (thesis eq. 3.15, block C of figure 3.4).

From the impact law :math:`v_o - v_p = -e (v_i - v_p)` with the platform velocity
unchanged by the impact:

.. math:: v_p = \\frac{v_{ref} + e \\hat v_i}{1 + e}

The platform's own reaction (derived, tested in ``tests/test_bounce_law.py``): for a
platform of mass ``M`` free during the short contact (the support spring's force changes
little in 10-20 ms), ball mass ``m``, ``μ = m/M``, true COR ``e``, momentum and
restitution give :math:`v_o = ((1+e) V + (μ - e) v_i)/(1 + μ)`, ``V`` the platform's
velocity before the impact, hence

.. math:: V = \\frac{v_{ref} + e v_i + μ (v_{ref} - v_i)}{1 + e}.

The correction :math:`μ (v_{ref} - v_i)/(1+e)` is 0.026 m/s for the lumped 10 kg plate
(0.2 m -> 0.2 m bounce: 9 % of 0.283 m/s) and 0.29 m/s for the 0.91 kg T-Flex
end-effector alone: it matters if a fixed COR is used. It does not matter with the COR
measured online against the platform velocity before the impact: that apparent COR is
:math:`e' = (e - μ)/(1 + μ)`, a constant, and the law with ``e'`` and ``μ = 0`` gives
exactly the same ``V``. The bouncer therefore uses ``mass_ratio = 0`` with the filtered
apparent COR; ``mass_ratio`` is there for a COR known from elsewhere.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class LawInput:
    v_ref: float  # wanted outgoing ball velocity, m/s
    v_i_pred: float  # predicted incoming ball velocity (< 0), m/s
    e: float  # COR
    mass_ratio: float = 0.0  # m_b / M_platform; 0 with the apparent COR


class Law1D:
    """Platform velocity at the impact for the wanted outgoing velocity."""

    def step(self, inp: LawInput) -> float:
        e, mu = inp.e, inp.mass_ratio
        return (inp.v_ref + e * inp.v_i_pred + mu * (inp.v_ref - inp.v_i_pred)) / (1.0 + e)


def outgoing_two_body(v_i: float, v_p: float, e: float, mass_ratio: float) -> float:
    """Ball's outgoing velocity after an impact on a free platform of mass m/mass_ratio
    (momentum + restitution; the forward model the law inverts)."""
    mu = mass_ratio
    return ((1.0 + e) * v_p + (mu - e) * v_i) / (1.0 + mu)
