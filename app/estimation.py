"""Platform estimation: from a plant's raw samples to the platform's pose, twist and
contact wrench, the estimator chosen by what the plant measures (``PlantSpec.sensing``).

A plant whose sensors are ``"wrench"`` (the thesis's lumped simulators) measures the
platform pose and the contact wrench directly; one whose sensors are ``"joint"`` (the
T-Flex, its simulator, the bridge) gives encoder angles and actuator torques, which
``app.tflex.wrench.ActuatorWrenchSensing`` maps through the robot's kinematics and dynamics.
"""

from __future__ import annotations

from typing import Protocol

from app.plant import PlantSpec, PlatformStates, SampleBatch


class PlatformEstimator(Protocol):
    """``SampleBatch -> PlatformStates``."""

    def __call__(self, batch: SampleBatch) -> PlatformStates: ...


class MeasuredPlatform:
    """The identity for ``"wrench"`` plants: pose = q, twist = qd, wrench = tau."""

    def __call__(self, batch: SampleBatch) -> PlatformStates:
        return PlatformStates(batch.t, batch.q, batch.qd, batch.tau)


def estimator_for(spec: PlantSpec) -> PlatformEstimator:
    """The estimator a plant needs, chosen by the sensors it declares (``spec.sensing``)."""
    if spec.sensing == "wrench":
        return MeasuredPlatform()
    from app.tflex.wrench import ActuatorWrenchSensing

    return ActuatorWrenchSensing()
