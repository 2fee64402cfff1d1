"""Configuration of the arm (the paper's Table I) and of the task, as frozen dataclasses.

One source of truth for every physical number: ``RodConfig`` defaults are Table I of
Singh, Sun & Zhao (ACC 2023) plus the integration settings of its Section V.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any, Literal

DampingModel = Literal["analytical_linear", "uniform"]
DAMPING_MODELS: tuple[str, ...] = ("analytical_linear", "uniform")
PhysicsBackend = Literal["fused", "pyelastica"]
PHYSICS_BACKENDS: tuple[PhysicsBackend, ...] = ("fused", "pyelastica")


@dataclass(frozen=True)
class RodConfig:
    """Physical and numerical parameters of the soft arm.

    Attributes:
        n_elements: Cosserat-rod elements; a multiple of 5 so that the 6 tracking points
            sit on nodes.
        length_m: rest length L [m].
        radius_m: radius, base = tip [m].
        density_kg_per_m3: material density [kg/m^3].
        youngs_modulus_pa: Young's modulus E [Pa].
        poisson_ratio: Poisson ratio; the shear modulus is E / (2 (1 + nu)) = E / 3.
        damping_model: ``"analytical_linear"`` is PyElastica's
            ``AnalyticalLinearDamper(damping_constant=...)``, the successor of the
            paper's "energy dissipation constant" (step responses settle in 9-15 s);
            ``"uniform"`` is ``uniform_damping_constant=...`` [1/s] (settles in ~1.5 s
            at 10).
        damping_constant: the damper constant (10 in the paper).
        time_step_s: integrator step dt [s] (PositionVerlet).
        control_period_s: sampling and control period Ts [s]; an integer multiple of dt.
        gravity: add gravity -9.81 m/s^2 along -z (not in the paper).
        tip_mass_kg: a point payload on the tip node [kg] (not in the paper): its
            inertia always, its weight when ``gravity`` is on. The damper keeps the
            bare rod's coefficients (a point mass adds no rotational inertia).
        physics_backend: how the rod is stepped, not what is simulated: ``"fused"``
            runs every substep of a control step in one numba call (3-4x faster);
            ``"pyelastica"`` is PyElastica's own ``PositionVerlet().step`` loop, the
            reference. Both give the same trajectories to about 1e-15 m
            (``soft_shape_envs.physics``).
    """

    n_elements: int = 50
    length_m: float = 1.0
    radius_m: float = 0.05
    density_kg_per_m3: float = 1000.0
    youngs_modulus_pa: float = 1.0e7
    poisson_ratio: float = 0.5
    damping_model: DampingModel = "analytical_linear"
    damping_constant: float = 10.0
    time_step_s: float = 1.0e-4
    control_period_s: float = 0.01
    gravity: bool = False
    tip_mass_kg: float = 0.0
    physics_backend: PhysicsBackend = "fused"

    def __post_init__(self) -> None:
        if not isinstance(self.n_elements, int) or self.n_elements < 5:
            raise ValueError(f"n_elements must be an integer >= 5, got {self.n_elements!r}")
        if self.n_elements % 5 != 0:
            raise ValueError(
                f"n_elements must be a multiple of 5 (tracking points sit on nodes), "
                f"got {self.n_elements}"
            )
        for name in (
            "length_m",
            "radius_m",
            "density_kg_per_m3",
            "youngs_modulus_pa",
            "time_step_s",
            "control_period_s",
        ):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        if not (0.0 <= self.poisson_ratio <= 0.5):
            raise ValueError(f"poisson_ratio must be in [0, 0.5], got {self.poisson_ratio!r}")
        if self.damping_model not in DAMPING_MODELS:
            raise ValueError(
                f"damping_model must be one of {DAMPING_MODELS}, got {self.damping_model!r}"
            )
        if not (
            isinstance(self.tip_mass_kg, (int, float))
            and math.isfinite(self.tip_mass_kg)
            and self.tip_mass_kg >= 0
        ):
            raise ValueError(
                f"tip_mass_kg must be a non-negative finite number, got {self.tip_mass_kg!r}"
            )
        if self.physics_backend not in PHYSICS_BACKENDS:
            raise ValueError(
                f"physics_backend must be one of {PHYSICS_BACKENDS}, got {self.physics_backend!r}"
            )
        if not (math.isfinite(self.damping_constant) and self.damping_constant >= 0):
            raise ValueError(
                f"damping_constant must be a non-negative number, got {self.damping_constant!r}"
            )
        ratio = self.control_period_s / self.time_step_s
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise ValueError(
                f"control_period_s ({self.control_period_s}) must be an integer multiple of "
                f"time_step_s ({self.time_step_s})"
            )
        # Axial CFL: dt < ds * sqrt(rho / E). Measured: 100 elements at dt = 1e-4 is
        # stable, 120 blows up; allow the measured-stable edge.
        limit = self.element_length_m * math.sqrt(self.density_kg_per_m3 / self.youngs_modulus_pa)
        if self.time_step_s > limit * (1.0 + 1e-9):
            max_elements = int(
                self.length_m
                * math.sqrt(self.density_kg_per_m3 / self.youngs_modulus_pa)
                / self.time_step_s
            )
            raise ValueError(
                f"n_elements={self.n_elements} is too many for time_step_s={self.time_step_s}: "
                f"the axial CFL limit dt <= ds*sqrt(rho/E) allows at most {max_elements} "
                f"elements (or reduce time_step_s below {limit:.3g} s)"
            )

    @property
    def element_length_m(self) -> float:
        """Rest length of one element, L / n_elements [m]."""
        return self.length_m / self.n_elements

    @property
    def shear_modulus_pa(self) -> float:
        """G = E / (2 (1 + nu)) [Pa]."""
        return self.youngs_modulus_pa / (2.0 * (1.0 + self.poisson_ratio))

    @property
    def substeps_per_control(self) -> int:
        """Integrator steps per control period, Ts / dt."""
        return round(self.control_period_s / self.time_step_s)

    @property
    def bending_stiffness_n_m2(self) -> float:
        """EI [N*m^2] of the circular cross-section."""
        return self.youngs_modulus_pa * math.pi * self.radius_m**4 / 4.0

    def tracking_nodes(self, n_points: int = 6) -> list[int]:
        """Node indices of the tracking points, base (0) to tip (n_elements)."""
        step = self.n_elements // (n_points - 1)
        return [i * step for i in range(n_points)]

    def to_dict(self) -> dict[str, Any]:
        """Every field by name (JSON-ready)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RodConfig:
        """The config of :meth:`to_dict`'s output (``ValueError`` naming unknown fields)."""
        names = {f.name for f in fields(cls)}
        unknown = set(data) - names
        if unknown:
            raise ValueError(f"unknown RodConfig fields: {sorted(unknown)}")
        return cls(**data)
