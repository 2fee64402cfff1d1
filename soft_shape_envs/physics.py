"""The one module that touches PyElastica: builds, steps, reads and resets the rod.

Everything PyElastica-specific (its module mixins, memory blocks, stepper, damper and
the API traps of version 1.0.0) stays here, so an API change is a one-file fix.
"""

from __future__ import annotations

from dataclasses import dataclass

import elastica as ea
import numpy as np
from numpy.typing import NDArray

from soft_shape_envs.config import RodConfig

GRAVITY_M_PER_S2 = 9.81
# A rod of length L cannot leave a ball of radius ~L around its base, and physical
# speeds of this arm stay far below these bounds; beyond them the integrator has blown up
# (which shows as huge velocities before any NaN appears).
MAX_SPEED_M_PER_S = 1.0e3
MAX_ANGULAR_SPEED_RAD_PER_S = 1.0e4
POSITION_BOUND_FACTOR = 2.0


class _ArmCollection(ea.BaseSystemCollection, ea.Constraints, ea.Forcing, ea.Damping, ea.CallBacks):
    """PyElastica system collection with the modules the arm needs."""


class _AppliedLoads(ea.NoForces):
    """Adds arrays the simulator owner rewrites in place (``using`` never returns the
    instance, so the owner passes the arrays in)."""

    def __init__(self, torques: NDArray[np.float64], forces: NDArray[np.float64] | None) -> None:
        super().__init__()
        self._torques = torques
        self._forces = forces

    def apply_forces(self, system: ea.CosseratRod, time: float = 0.0) -> None:
        if self._forces is not None:
            system.external_forces += self._forces

    def apply_torques(self, system: ea.CosseratRod, time: float = 0.0) -> None:
        # external_torques is in the material frame: rows d1, d2, twist. Add, never
        # overwrite: other forcings may have written to it.
        system.external_torques += self._torques


def _clamped_rod(collection: _ArmCollection, config: RodConfig) -> ea.CosseratRod:
    """The Table I rod, appended to ``collection`` with its base clamped."""
    rod = ea.CosseratRod.straight_rod(
        n_elements=config.n_elements,
        start=np.zeros(3),
        direction=np.array([0.0, 0.0, 1.0]),
        normal=np.array([1.0, 0.0, 0.0]),
        base_length=config.length_m,
        base_radius=config.radius_m,
        density=config.density_kg_per_m3,
        youngs_modulus=config.youngs_modulus_pa,
        shear_modulus=config.shear_modulus_pa,  # 1.0.0 rejects poisson_ratio=
    )
    collection.append(rod)
    collection.constrain(rod).using(
        ea.OneEndFixedBC, constrained_position_idx=(0,), constrained_director_idx=(0,)
    )
    return rod


@dataclass(frozen=True)
class RodState:
    """Full kinematic state of the rod (copies, lab frame unless stated).

    Attributes:
        positions_m: (3, n_elements + 1) node positions.
        directors: (3, 3, n_elements) PyElastica directors Q (rows d1, d2, d3).
        velocities_m_per_s: (3, n_elements + 1) node velocities.
        omegas_rad_per_s: (3, n_elements) element angular velocities, material frame.
    """

    positions_m: NDArray[np.float64]
    directors: NDArray[np.float64]
    velocities_m_per_s: NDArray[np.float64]
    omegas_rad_per_s: NDArray[np.float64]


class ArmSimulator:
    """One clamped Cosserat rod (Table I) with element torques held between calls.

    Args:
        config: the rod's physical and numerical parameters.
    """

    def __init__(self, config: RodConfig) -> None:
        self.config = config
        n = config.n_elements
        self.element_torques = np.zeros((3, n))
        """Element torques (3, n_elements) [N*m], material frame; rewrite in place."""
        self._gravity_forces: NDArray[np.float64] | None = None
        self._collection = _ArmCollection()
        self.rod = _clamped_rod(self._collection, config)
        if config.damping_model == "analytical_linear":
            damping = {"damping_constant": config.damping_constant}
        else:
            damping = {"uniform_damping_constant": config.damping_constant}
        self._collection.dampen(self.rod).using(
            ea.AnalyticalLinearDamper, time_step=config.time_step_s, **damping
        )
        if config.gravity:
            self._gravity_forces = np.zeros((3, n + 1))
        self._collection.add_forcing_to(self.rod).using(
            _AppliedLoads, torques=self.element_torques, forces=self._gravity_forces
        )
        self._collection.finalize()
        # After finalize the rod arrays are views into the memory block: the gravity
        # load uses the final masses.
        if self._gravity_forces is not None:
            self._gravity_forces[2] = -GRAVITY_M_PER_S2 * self.rod.mass
        self._stepper = ea.PositionVerlet()
        self._dt = np.float64(config.time_step_s)
        self.time_s = 0.0
        self._initial = self._snapshot()
        self._tracking_nodes = np.array(config.tracking_nodes())
        # orientation of a tracking point: the element just below its node (element 0
        # for the base)
        self._tracking_elements = np.maximum(self._tracking_nodes - 1, 0)

    def _snapshot(self) -> tuple[NDArray[np.float64], ...]:
        rod = self.rod
        return (
            rod.position_collection.copy(),
            rod.director_collection.copy(),
            rod.velocity_collection.copy(),
            rod.omega_collection.copy(),
            rod.acceleration_collection.copy(),
            rod.alpha_collection.copy(),
        )

    def reset(self) -> None:
        """Restore the straight rest state in place (the arrays are memory-block views)."""
        rod = self.rod
        targets = (
            rod.position_collection,
            rod.director_collection,
            rod.velocity_collection,
            rod.omega_collection,
            rod.acceleration_collection,
            rod.alpha_collection,
        )
        for target, saved in zip(targets, self._initial, strict=True):
            target[...] = saved
        self.element_torques[...] = 0.0
        self.time_s = 0.0

    def advance(self, n_substeps: int) -> None:
        """Integrate ``n_substeps`` PositionVerlet steps of dt with the current torques."""
        step = self._stepper.step  # extend_stepper_interface's do_step is broken in 1.0.0
        collection = self._collection
        time = np.float64(self.time_s)
        dt = self._dt
        for _ in range(n_substeps):
            time = step(collection, time, dt)
        self.time_s = float(time)

    def state(self) -> RodState:
        rod = self.rod
        return RodState(
            positions_m=rod.position_collection.copy(),
            directors=rod.director_collection.copy(),
            velocities_m_per_s=rod.velocity_collection.copy(),
            omegas_rad_per_s=rod.omega_collection.copy(),
        )

    def tracking(
        self,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Tracking-point poses and rates.

        Returns:
            positions (6, 3) [m], orientations (6, 3, 3) (columns d1, d2, d3, lab frame),
            velocities (6, 3) [m/s], angular velocities (6, 3) [rad/s] (material frame).
        """
        rod = self.rod
        nodes, elements = self._tracking_nodes, self._tracking_elements
        positions = rod.position_collection[:, nodes].T.copy()
        # director rows are d1, d2, d3; R has them as columns
        orientations = np.transpose(rod.director_collection[:, :, elements], (2, 1, 0)).copy()
        velocities = rod.velocity_collection[:, nodes].T.copy()
        omegas = rod.omega_collection[:, elements].T.copy()
        return positions, orientations, velocities, omegas

    def is_diverged(self) -> bool:
        """True if the state is non-finite or beyond physical bounds (a blow-up)."""
        rod = self.rod
        positions = rod.position_collection
        velocities = rod.velocity_collection
        omegas = rod.omega_collection
        if not (
            np.isfinite(positions).all()
            and np.isfinite(velocities).all()
            and np.isfinite(omegas).all()
        ):
            return True
        bound = POSITION_BOUND_FACTOR * self.config.length_m
        return bool(
            np.abs(positions).max() > bound
            or np.abs(velocities).max() > MAX_SPEED_M_PER_S
            or np.abs(omegas).max() > MAX_ANGULAR_SPEED_RAD_PER_S
        )


def bare_pyelastica_loop(config: RodConfig, n_substeps: int, torque: float = 1.0) -> float:
    """Time a plain PyElastica loop of the same rod (no env): seconds per substep.

    The rod, boundary condition, damper and a constant torque forcing are set up as a
    user of PyElastica would; used by ``softarm bench env`` as the baseline.
    """
    import time

    collection = _ArmCollection()
    rod = _clamped_rod(collection, config)
    collection.dampen(rod).using(
        ea.AnalyticalLinearDamper,
        damping_constant=config.damping_constant,
        time_step=config.time_step_s,
    )
    torques = np.zeros((3, config.n_elements))
    torques[0] = torque * config.element_length_m
    collection.add_forcing_to(rod).using(_AppliedLoads, torques=torques, forces=None)
    collection.finalize()
    stepper = ea.PositionVerlet()
    t = np.float64(0.0)
    dt = np.float64(config.time_step_s)
    start = time.perf_counter()
    for _ in range(n_substeps):
        t = stepper.step(collection, t, dt)
    return (time.perf_counter() - start) / n_substeps
