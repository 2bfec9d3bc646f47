"""Physical parameters of the throwing set-up: nominal and "reality gap" values."""

from __future__ import annotations

import dataclasses
import numbers
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class PhysicsParams:
    """Everything about the simulated world that a user may change at ``gym.make``.

    Pass a dict of field overrides as ``gym.make(id, physics={...})``.
    """

    timestep: float = 0.002
    """Physics step (s)."""
    kp: float = 400.0
    """Position gain of the arm's joint actuators (Nm/rad)."""
    kv: float = 20.0
    """Velocity gain of the arm's joint actuators (Nm s/rad)."""
    joint_damping: float = 1.0
    """Viscous damping of each arm joint (Nm s/rad), as in the URDF."""
    ball_mass: float = 0.057
    """Ball mass (kg)."""
    ball_radius: float = 0.033
    """Ball radius (m)."""
    spoon_length: float = 0.30
    """Length of the spoon's stick from the hand to the cup centre (m)."""
    spoon_stiffness: float = 8.0
    """Stiffness of the spoon's sprung hinge (Nm/rad)."""
    spoon_damping: float = 0.1
    """Damping of the spoon's hinge (Nm s/rad)."""
    friction: float = 0.6
    """Sliding friction between ball and spoon, body and floor."""
    control_delay: float = 0.0
    """Delay between command and actuator (s), rounded to physics steps."""
    execution_noise: float = 0.0
    """Throw-to-throw execution noise: standard deviation of the relative error of the executed
    duration, and (times 0.1 rad) of a smooth offset on the joint references, seeded by ``reset``."""

    def __post_init__(self) -> None:
        # Any real number (numpy scalars included) is stored as a float; bools are not numbers here.
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise ValueError(
                    f"physics.{f.name} must be a real number, got {value!r} ({type(value).__name__})"
                )
            object.__setattr__(self, f.name, float(value))
        positive = ("timestep", "kp", "kv", "ball_mass", "ball_radius", "spoon_length", "spoon_stiffness")
        for name in positive:
            value = getattr(self, name)
            if not (value > 0 and value < float("inf")):
                raise ValueError(f"physics.{name} must be a positive finite number, got {value!r}")
        for name in ("joint_damping", "spoon_damping", "friction", "control_delay", "execution_noise"):
            value = getattr(self, name)
            if not (0 <= value < float("inf")):
                raise ValueError(f"physics.{name} must be a finite number >= 0, got {value!r}")
        if self.timestep > 0.01:
            raise ValueError(f"physics.timestep must be <= 0.01 s for stable contacts, got {self.timestep}")

    def replace(self, overrides: dict[str, Any] | None) -> PhysicsParams:
        """A copy with ``overrides`` applied; unknown names raise ``ValueError``."""
        if not overrides:
            return self
        known = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ValueError(f"unknown physics parameter(s) {unknown}; known: {sorted(known)}")
        return dataclasses.replace(self, **overrides)

    def as_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)


NOMINAL = PhysicsParams()

#: The stand-in for the paper's real robot: a fixed set of differences from NOMINAL, plus
#: seeded execution noise. See docs/environment.md for their measured effect.
REALITY_GAP = dataclasses.replace(
    NOMINAL,
    kp=250.0,  # a softer position loop: more tracking lag
    joint_damping=3.0,  # more joint friction than the URDF says
    ball_mass=0.08,  # a heavier, larger ball
    ball_radius=0.036,
    spoon_stiffness=12.0,  # a stiffer, better damped spoon than modelled: less whip
    spoon_damping=0.2,
    friction=0.8,
    control_delay=0.01,  # 10 ms command latency (shifts the open-loop throw in time only)
    execution_noise=0.01,  # 1 % duration jitter, ~1 mrad reference wobble, per throw
)
