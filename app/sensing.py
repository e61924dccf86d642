"""Sensing: from a plant's raw samples to the platform's pose, twist and contact wrench.

A plant with ``sensing == "wrench"`` (the thesis's lumped simulators) measures the platform
pose and the contact wrench directly; a plant with ``sensing == "joint"`` (the T-Flex, its
simulator, the bridge) gives encoder angles and actuator torques, which
``app.tflex.sensing.TFlexSensing`` maps through the robot's kinematics and dynamics.
"""

from __future__ import annotations

from typing import Protocol

from app.plant import PlantSpec, PlatformStates, SampleBatch


class SensingBlock(Protocol):
    """``SampleBatch -> PlatformStates``."""

    def __call__(self, batch: SampleBatch) -> PlatformStates: ...


class DirectSensing:
    """Identity sensing for ``"wrench"`` plants: pose = q, twist = qd, wrench = tau."""

    def __call__(self, batch: SampleBatch) -> PlatformStates:
        return PlatformStates(batch.t, batch.q, batch.qd, batch.tau)


def sensing_for(spec: PlantSpec) -> SensingBlock:
    """The sensing block a plant needs, chosen by its declared ``sensing``."""
    if spec.sensing == "wrench":
        return DirectSensing()
    from app.tflex.sensing import TFlexSensing

    return TFlexSensing()
