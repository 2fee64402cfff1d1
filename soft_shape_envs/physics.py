"""The one module that touches PyElastica: builds, steps, reads and resets the rod.

Everything PyElastica-specific (its module mixins, memory blocks, stepper, damper and
the API traps of version 1.0.0) stays here, so an API change is a one-file fix.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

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


def _straight_rod(config: RodConfig) -> ea.CosseratRod:
    """The Table I rod at rest: base at the origin, pointing up (+z), normal +x."""
    return ea.CosseratRod.straight_rod(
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


def _clamped_rod(collection: _ArmCollection, config: RodConfig) -> ea.CosseratRod:
    """The Table I rod, appended to ``collection`` with its base clamped."""
    rod = _straight_rod(config)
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


# -- many arms in one memory block ------------------------------------------------------


class _BlockOperator:
    """Label of one operator in the collection's feature groups (``OperatorGroupFIFO``
    keys operators by the identity of such an object)."""


class _BlockClampedBases:
    """``OneEndFixedBC`` for every rod of a memory block at once: node 0 and the
    directors of element 0 of each rod held at their rest values.

    Args:
        block: the memory block.
        base_nodes: slice selecting the first node of every rod in the block.
        base_elements: slice selecting the first element of every rod.
    """

    def __init__(self, block: Any, base_nodes: slice, base_elements: slice) -> None:
        self._block = block
        self._nodes = base_nodes
        self._elements = base_elements
        self._positions = block.position_collection[:, base_nodes].copy()
        self._directors = block.director_collection[:, :, base_elements].copy()

    def constrain_values(self, time: np.float64) -> None:
        self._block.position_collection[:, self._nodes] = self._positions
        self._block.director_collection[:, :, self._elements] = self._directors

    def constrain_rates(self, time: np.float64) -> None:
        self._block.velocity_collection[:, self._nodes] = 0.0
        self._block.omega_collection[:, self._elements] = 0.0


class _BlockDamper:
    """PyElastica's ``AnalyticalLinearDamper`` applied to a whole memory block.

    The coefficients are computed per rod exactly as the damper computes them (same
    expressions, same inputs), laid out on the block; ghost elements get 1 (no-op).

    Args:
        block: the memory block.
        rods: the rods in block order (their arrays are views into the block).
        element_slices: each rod's element columns in the block.
        config: damping model, constant and time step.
    """

    def __init__(
        self,
        block: Any,
        rods: list[ea.CosseratRod],
        element_slices: list[slice],
        config: RodConfig,
    ) -> None:
        self._block = block
        constant = config.damping_constant
        dt = config.time_step_s
        self._uniform = config.damping_model != "analytical_linear"
        if self._uniform:
            # uniform_damping_constant: one scalar for translation and rotation
            self._translational = np.exp(-constant * dt)
            self._rotational_scalar = self._translational
            self._rotational = np.ones(0)
            return
        # damping_constant (deprecated protocol): translational exp(-c dt); rotational
        # exp(-c dt m_e diag(J^-1)) raised to the dilatation power
        self._translational = np.exp(-constant * dt)
        self._rotational_scalar = 1.0
        self._rotational = np.ones((3, block.n_elems))
        for rod, columns in zip(rods, element_slices, strict=True):
            nodal_mass = rod.mass
            element_mass = 0.5 * (nodal_mass[1:] + nodal_mass[:-1])
            element_mass[0] += 0.5 * nodal_mass[0]
            element_mass[-1] += 0.5 * nodal_mass[-1]
            self._rotational[:, columns] = np.exp(
                -constant * dt * element_mass * np.diagonal(rod.inv_mass_second_moment_of_inertia).T
            )

    def dampen_rates(self, time: np.float64) -> None:
        block = self._block
        block.velocity_collection *= self._translational
        if self._uniform:
            block.omega_collection *= self._rotational_scalar
        else:
            block.omega_collection *= np.power(self._rotational, block.dilatation)


class _BlockLoads:
    """Adds block-shaped torque (and force) arrays the owner rewrites in place; their
    ghost columns stay zero."""

    def __init__(
        self,
        block: Any,
        torques: NDArray[np.float64],
        forces: NDArray[np.float64] | None,
    ) -> None:
        self._block = block
        self._torques = torques
        self._forces = forces

    def apply_loads(self, time: np.float64) -> None:
        if self._forces is not None:
            self._block.external_forces += self._forces
        # material frame, add (never overwrite), as _AppliedLoads does for one rod
        self._block.external_torques += self._torques


def _register(group: Any, operator: Any) -> _BlockOperator:
    """Append one operator to a collection feature group (``OperatorGroupFIFO``, which
    keys by ``id(label)``: keep the returned label alive so that id is never reused)."""
    label = _BlockOperator()
    group.append_id(label)
    group.add_operators(label, [operator])
    return label


class BatchedArmSimulator:
    """``n_arms`` independent clamped rods (Table I) integrated as one PyElastica system.

    PyElastica puts rods of the exact ``CosseratRod`` type into one memory block at
    ``finalize()``; this class then registers ONE boundary condition, ONE damper and
    ONE load operator acting on the whole block instead of one of each per rod, which
    removes most of the per-rod Python dispatch. Each arm's trajectory equals an
    :class:`ArmSimulator` with the same torques (the block kernels are element-wise the
    same arithmetic; ghost nodes and elements between rods get zero loads).

    Args:
        config: the rod's physical and numerical parameters (shared by all arms).
        n_arms: number of arms K.
    """

    def __init__(self, config: RodConfig, n_arms: int) -> None:
        if not isinstance(n_arms, int) or isinstance(n_arms, bool) or n_arms < 1:
            raise ValueError(f"n_arms must be a positive integer, got {n_arms!r}")
        self.config = config
        self.n_arms = n_arms
        n = config.n_elements
        self._collection = _ArmCollection()
        self.rods = [_straight_rod(config) for _ in range(n_arms)]
        for rod in self.rods:
            self._collection.append(rod)
        self._collection.finalize()
        blocks = list(self._collection.final_systems())
        if len(blocks) != 1 or getattr(blocks[0], "n_rods", None) != n_arms:
            raise RuntimeError(
                "PyElastica did not put the arms into one memory block; "
                f"got systems {[type(b).__name__ for b in blocks]}"
            )
        block: Any = blocks[0]
        self._block = block
        # Layout of PyElastica 1.0.0 straight-rod blocks: rod k starts at node and
        # element k * (n + 2) (one ghost node and two ghost elements between rods).
        stride = n + 2
        self._stride = stride
        starts = np.arange(n_arms) * stride
        if not (
            np.array_equal(block.start_idx_in_rod_nodes, starts)
            and np.array_equal(block.start_idx_in_rod_elems, starts)
            and np.array_equal(np.asarray(block.system_idx_list), np.arange(n_arms))
            and block.n_elems == n_arms * stride - 2
        ):
            raise RuntimeError("unexpected PyElastica memory-block layout")
        self._node_slices = [slice(s, s + n + 1) for s in starts]
        self._element_slices = [slice(s, s + n) for s in starts]

        # Loads: a (3, K * stride) buffer whose first n_elems columns are block-shaped;
        # element_torques is a (K, 3, n) view of its non-ghost columns.
        torque_buffer = np.zeros((3, n_arms * stride))
        self._block_torques = torque_buffer[:, : block.n_elems]
        self.element_torques: NDArray[np.float64] = torque_buffer.reshape(3, n_arms, stride)[
            :, :, :n
        ].transpose(1, 0, 2)
        """Element torques (K, 3, n_elements) [N*m], material frame; rewrite in place."""
        block_forces: NDArray[np.float64] | None = None
        if config.gravity:
            block_forces = np.zeros((3, block.n_nodes))
            for rod, rod_nodes in zip(self.rods, self._node_slices, strict=True):
                block_forces[2, rod_nodes] = -GRAVITY_M_PER_S2 * rod.mass

        collection = self._collection
        clamp = _BlockClampedBases(block, slice(0, None, stride), slice(0, None, stride))
        damper = _BlockDamper(block, self.rods, self._element_slices, config)
        loads = _BlockLoads(block, self._block_torques, block_forces)
        # The stepper calls constrain_values, then synchronize (loads), then
        # constrain_rates followed by damping, as for per-rod operators.
        self._operator_labels = [
            _register(collection._feature_group_constrain_values, clamp.constrain_values),
            _register(collection._feature_group_constrain_rates, clamp.constrain_rates),
            _register(collection._feature_group_damping, damper.dampen_rates),
            _register(collection._feature_group_synchronize, loads.apply_loads),
        ]
        # as Constraints._finalize_constraints does at t = 0
        collection.constrain_values(np.float64(0.0))
        collection.constrain_rates(np.float64(0.0))

        self._stepper = ea.PositionVerlet()
        self._dt = np.float64(config.time_step_s)
        self._time = np.float64(0.0)
        self._substeps_since_reset = np.zeros(n_arms, dtype=np.int64)
        # arm clocks as ArmSimulator accumulates them (two half steps per substep), so
        # that times match to the last bit
        self._clock = np.zeros(1)
        self._initial = tuple(array.copy() for array in self._state_arrays())
        nodes = np.array(config.tracking_nodes())
        self._tracking_nodes = starts[:, None] + nodes[None, :]
        self._tracking_elements = starts[:, None] + np.maximum(nodes - 1, 0)[None, :]
        self._all_nodes = starts[:, None] + np.arange(n + 1)[None, :]
        self._all_elements = starts[:, None] + np.arange(n)[None, :]

    def _state_arrays(self) -> tuple[NDArray[np.float64], ...]:
        block = self._block
        return (
            block.position_collection,
            block.velocity_collection,
            block.acceleration_collection,
            block.director_collection,
            block.omega_collection,
            block.alpha_collection,
        )

    @property
    def time_s(self) -> NDArray[np.float64]:
        """(K,) simulated time of each arm since its last reset [s]."""
        self._extend_clock(int(self._substeps_since_reset.max()))
        return self._clock[self._substeps_since_reset]

    def _extend_clock(self, n_substeps: int) -> None:
        if n_substeps < len(self._clock):
            return
        ticks = [float(self._clock[-1])]
        half = 0.5 * self._dt
        # grow geometrically: the table is rebuilt O(log n) times
        for _ in range(max(n_substeps + 1, 2 * len(self._clock)) - len(self._clock)):
            time = np.float64(ticks[-1])
            time += half
            time += half
            ticks.append(float(time))
        self._clock = np.concatenate([self._clock, ticks[1:]])

    def reset(self, indices: Any = None) -> None:
        """Restore the straight rest state of the arms ``indices`` (default all), in place;
        their torques are zeroed and their clocks restart. Other arms are untouched."""
        arms = range(self.n_arms) if indices is None else np.atleast_1d(indices)
        for k in arms:
            nodes = self._node_slices[int(k)]
            elements = self._element_slices[int(k)]
            columns = (nodes, nodes, nodes, elements, elements, elements)
            for target, saved, cols in zip(
                self._state_arrays(), self._initial, columns, strict=True
            ):
                target[..., cols] = saved[..., cols]
            self.element_torques[int(k)] = 0.0
            self._substeps_since_reset[int(k)] = 0

    def advance(self, n_substeps: int) -> None:
        """Integrate every arm ``n_substeps`` PositionVerlet steps with current torques."""
        step = self._stepper.step
        collection = self._collection
        time = self._time
        dt = self._dt
        for _ in range(n_substeps):
            time = step(collection, time, dt)
        self._time = time
        self._substeps_since_reset += n_substeps

    def tracking(
        self,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Tracking-point poses and rates of every arm (see :meth:`ArmSimulator.tracking`).

        Returns:
            positions (K, 6, 3) [m], orientations (K, 6, 3, 3) (columns d1, d2, d3, lab
            frame), velocities (K, 6, 3) [m/s], angular velocities (K, 6, 3) [rad/s]
            (material frame).
        """
        block = self._block
        nodes, elements = self._tracking_nodes, self._tracking_elements
        positions = block.position_collection[:, nodes].transpose(1, 2, 0).copy()
        orientations = block.director_collection[:, :, elements].transpose(2, 3, 1, 0).copy()
        velocities = block.velocity_collection[:, nodes].transpose(1, 2, 0).copy()
        omegas = block.omega_collection[:, elements].transpose(1, 2, 0).copy()
        return positions, orientations, velocities, omegas

    def state(self, arm: int) -> RodState:
        """Full state of one arm (copies)."""
        rod = self.rods[arm]
        return RodState(
            positions_m=rod.position_collection.copy(),
            directors=rod.director_collection.copy(),
            velocities_m_per_s=rod.velocity_collection.copy(),
            omegas_rad_per_s=rod.omega_collection.copy(),
        )

    def is_diverged(self) -> NDArray[np.bool_]:
        """(K,) True where an arm's state is non-finite or beyond physical bounds."""
        block = self._block
        positions = block.position_collection[:, self._all_nodes]  # (3, K, n + 1)
        velocities = block.velocity_collection[:, self._all_nodes]
        omegas = block.omega_collection[:, self._all_elements]
        finite = (
            np.isfinite(positions).all(axis=(0, 2))
            & np.isfinite(velocities).all(axis=(0, 2))
            & np.isfinite(omegas).all(axis=(0, 2))
        )
        with np.errstate(invalid="ignore"):
            bound = POSITION_BOUND_FACTOR * self.config.length_m
            beyond = (
                (np.abs(positions).max(axis=(0, 2)) > bound)
                | (np.abs(velocities).max(axis=(0, 2)) > MAX_SPEED_M_PER_S)
                | (np.abs(omegas).max(axis=(0, 2)) > MAX_ANGULAR_SPEED_RAD_PER_S)
            )
        return np.asarray(~finite | beyond)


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
