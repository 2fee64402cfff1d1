"""The one module that touches PyElastica: builds, steps, reads and resets the arms.

Everything PyElastica-specific (its module mixins, memory blocks, stepper, damper,
private numba kernels and the API traps of version 1.0.0) stays here, so an API change
is a one-file fix.

One simulator, :class:`ArmSimulator`, integrates K >= 1 clamped rods held in one
PyElastica memory block; the single env is the block of one rod. Two backends step it
(``RodConfig.physics_backend``):

- ``"pyelastica"`` (the reference): PyElastica's own ``PositionVerlet().step`` loop,
  one Python call per substep, with one clamp, one damper and one load operator acting
  on the whole block.
- ``"fused"`` (the default): one numba call runs all the substeps of a control step,
  in the order ``PositionVerlet().step`` does, rod by rod: each rod runs its substeps
  on its own columns of the block (rods are independent within a control step, and
  one rod's working set stays in cache), and the rods are shared among
  ``physics_threads`` threads (numba ``prange``; one thread runs a serial build that
  never starts numba's thread pool). The rod equations are
  :mod:`soft_shape_envs.cosserat_kernels`, allocation-free copies of PyElastica's
  kernels with the same floating-point operations in the same order (bitwise equal
  to them, tested); the clamp, damper and applied loads, numpy code in the reference,
  are loops with the same operations too. So the result does not depend on the thread
  count, bit for bit. Positions agree with the reference to about 1e-15 m after
  30 000 substeps; they are bitwise equal when numpy's AVX512 code paths are off
  (``NPY_DISABLE_CPU_FEATURES="X86_V4 AVX512_ICL AVX512_SPR"``), because numpy's
  vectorised ``np.power`` (used by the reference damper) differs from C ``pow`` by one
  ulp in a few per cent of values.

:class:`PlainPyElasticaArm` is the rod set up the way a PyElastica user would (one
boundary condition, damper and forcing object per rod): the baseline of
``softarm bench env`` and the oracle the tests hold the simulator against.
"""

from __future__ import annotations

import time as _time
from dataclasses import dataclass
from typing import Any

import elastica as ea
import numba
import numpy as np
from elastica.version import VERSION as PYELASTICA_VERSION
from numpy.typing import NDArray

from soft_shape_envs.config import RodConfig
from soft_shape_envs.cosserat_kernels import (
    accelerations,
    internal_forces,
    internal_torques,
    kinematic_half_step,
)

GRAVITY_M_PER_S2 = 9.81
# A rod of length L cannot leave a ball of radius ~L around its base, and physical
# speeds of this arm stay far below these bounds; beyond them the integrator has blown up
# (which shows as huge velocities before any NaN appears).
MAX_SPEED_M_PER_S = 1.0e3
MAX_ANGULAR_SPEED_RAD_PER_S = 1.0e4
POSITION_BOUND_FACTOR = 2.0
# The fused backend repeats the arithmetic of this release's kernels (and relies on its
# memory-block layout); another release may change either.
FUSED_PYELASTICA_VERSIONS = ("1.0.0",)


class PhysicsBackendError(RuntimeError):
    """The fused backend cannot run here (PyElastica version or memory-block layout)."""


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


# -- block operators of the reference backend --------------------------------------------


class _BlockOperator:
    """Label of one operator in the collection's feature groups (``OperatorGroupFIFO``
    keys operators by the identity of such an object)."""


class _BlockClampedBases:
    """``OneEndFixedBC`` for every rod of a memory block at once: node 0 and the
    directors of element 0 of each rod held at their rest values.

    Args:
        block: the memory block.
        n_rods: rods in the block.
        stride: block columns from one rod's first node (and element) to the next's.
    """

    def __init__(self, block: Any, n_rods: int, stride: int) -> None:
        self._block = block
        # basic slices, not index arrays: numpy assigns through them several times faster
        self._bases = slice(0, None, stride)
        self.nodes = np.arange(n_rods, dtype=np.int64) * stride
        """(K,) block index of the first node (and first element) of every rod."""
        self.positions = block.position_collection[:, self._bases].copy()
        """(3, K) rest positions of the base nodes [m]."""
        self.directors = block.director_collection[:, :, self._bases].copy()
        """(3, 3, K) rest directors of the base elements."""

    def constrain_values(self, time: np.float64) -> None:
        self._block.position_collection[:, self._bases] = self.positions
        self._block.director_collection[:, :, self._bases] = self.directors

    def constrain_rates(self, time: np.float64) -> None:
        self._block.velocity_collection[:, self._bases] = 0.0
        self._block.omega_collection[:, self._bases] = 0.0


class _BlockDamper:
    """PyElastica's ``AnalyticalLinearDamper`` applied to a whole memory block.

    The coefficients are computed per rod exactly as the damper computes them (same
    expressions, same inputs), laid out on the block; ghost elements get 1 (no-op).

    Args:
        block: the memory block.
        rods: the rods in block order (their arrays are views into the block).
        element_slices: each rod's element columns in the block.
        config: damping model, constant and time step.

    Attributes:
        translational: the factor on every node velocity per substep.
        rotational: (3, n_block_elements) factors on the angular velocities.
        by_dilatation: True if ``rotational`` is raised to the element dilatation
            (``damping_constant=``), False if it multiplies as it is (uniform).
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
        self.translational = float(np.exp(-constant * dt))
        self.by_dilatation = config.damping_model == "analytical_linear"
        if not self.by_dilatation:
            # uniform_damping_constant: one scalar for translation and rotation
            self.rotational = np.full((3, block.n_elems), self.translational)
            self._rotational_scalar = self.translational
            return
        # damping_constant (deprecated protocol): translational exp(-c dt); rotational
        # exp(-c dt m_e diag(J^-1)) raised to the dilatation power
        self.rotational = np.ones((3, block.n_elems))
        for rod, columns in zip(rods, element_slices, strict=True):
            nodal_mass = rod.mass
            element_mass = 0.5 * (nodal_mass[1:] + nodal_mass[:-1])
            element_mass[0] += 0.5 * nodal_mass[0]
            element_mass[-1] += 0.5 * nodal_mass[-1]
            self.rotational[:, columns] = np.exp(
                -constant * dt * element_mass * np.diagonal(rod.inv_mass_second_moment_of_inertia).T
            )

    def dampen_rates(self, time: np.float64) -> None:
        block = self._block
        block.velocity_collection *= self.translational
        if self.by_dilatation:
            block.omega_collection *= np.power(self.rotational, block.dilatation)
        else:
            block.omega_collection *= self._rotational_scalar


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
        self.torques = torques
        self.forces = forces

    def apply_loads(self, time: np.float64) -> None:
        if self.forces is not None:
            self._block.external_forces += self.forces
        # material frame, add (never overwrite), as _AppliedLoads does for one rod
        self._block.external_torques += self.torques


def _register(group: Any, operator: Any) -> _BlockOperator:
    """Append one operator to a collection feature group (``OperatorGroupFIFO``, which
    keys by ``id(label)``: keep the returned label alive so that id is never reused)."""
    label = _BlockOperator()
    group.append_id(label)
    group.add_operators(label, [operator])
    return label


# -- the fused backend -----------------------------------------------------------------


@numba.njit(cache=True)  # type: ignore[misc]
def _advance_rod(
    n_substeps: int,
    dt: np.float64,
    rod: int,
    start: int,
    n: int,
    block_start: bool,
    block_end: bool,
    arrays: tuple[NDArray[np.float64], ...],
    translational_damping: float,
    damping_by_dilatation: bool,
    has_applied_forces: bool,
    scratch_elements: NDArray[np.float64],
    scratch_voronoi: NDArray[np.float64],
) -> None:
    """``n_substeps`` of ``PositionVerlet().step`` on one rod of the block, in its order.

    Each substep: kinematic half step, clamp values, internal forces and torques,
    applied loads, accelerations, dynamic step, clamp rates, damper, second kinematic
    half step, clamp values, zeroing of the external loads, on the rod's own columns
    (``start``, ``n`` elements). The rod kernels are
    :mod:`soft_shape_envs.cosserat_kernels` (PyElastica's arithmetic without its
    temporaries); the dynamic step, zeroing, clamp, damper and loads repeat the
    reference operators' arithmetic element by element. ``arrays`` is
    :meth:`ArmSimulator._fused_argument_tuple`'s tuple.
    """
    (
        position,
        director,
        velocity,
        omega,
        acceleration,
        alpha,
        volume,
        lengths,
        tangents,
        radius,
        rest_lengths,
        rest_voronoi_lengths,
        dilatation,
        voronoi_dilatation,
        sigma,
        rest_sigma,
        shear_matrix,
        internal_stress,
        internal_forces_out,
        bend_matrix,
        rest_kappa,
        kappa,
        mass_second_moment_of_inertia,
        internal_couple,
        dilatation_rate,
        internal_torques_out,
        mass,
        inv_mass_second_moment_of_inertia,
        external_forces,
        external_torques,
        base_positions,
        base_directors,
        rotational_damping,
        applied_torques,
        applied_forces,
    ) = arrays
    half = 0.5 * dt
    for substep in range(n_substeps):
        kinematic_half_step(half, position, director, velocity, omega, start, n)
        _clamp_values(position, director, base_positions, base_directors, rod, start)
        internal_forces(
            position,
            volume,
            lengths,
            tangents,
            radius,
            rest_lengths,
            rest_voronoi_lengths,
            dilatation,
            voronoi_dilatation,
            director,
            sigma,
            rest_sigma,
            shear_matrix,
            internal_stress,
            internal_forces_out,
            start,
            n,
            block_end,
            scratch_elements,
            substep == n_substeps - 1,  # the radius feeds nothing: the last one only
        )
        internal_torques(
            position,
            velocity,
            tangents,
            lengths,
            rest_lengths,
            director,
            rest_voronoi_lengths,
            bend_matrix,
            rest_kappa,
            kappa,
            voronoi_dilatation,
            mass_second_moment_of_inertia,
            omega,
            internal_stress,
            internal_couple,
            dilatation,
            dilatation_rate,
            internal_torques_out,
            start,
            n,
            block_start,
            block_end,
            scratch_voronoi,
            scratch_elements,
        )
        if has_applied_forces:
            _add_scaled(external_forces, 1.0, applied_forces, start, start + n + 1)
        _add_scaled(external_torques, 1.0, applied_torques, start, start + n)
        accelerations(
            acceleration,
            internal_forces_out,
            external_forces,
            mass,
            alpha,
            inv_mass_second_moment_of_inertia,
            internal_torques_out,
            external_torques,
            dilatation,
            start,
            n,
        )
        # overload_operator_dynamic_numba: (v, omega) += dt (a, alpha)
        _add_scaled(velocity, dt, acceleration, start, start + n + 1)
        _add_scaled(omega, dt, alpha, start, start + n)
        for i in range(3):
            velocity[i, start] = 0.0
            omega[i, start] = 0.0
        _scale(velocity, translational_damping, start, start + n + 1)
        if damping_by_dilatation:
            _dampen_by_dilatation(omega, rotational_damping, dilatation, start, n)
        else:
            for i in range(3):
                row = omega[i, start : start + n]
                factors = rotational_damping[i, start : start + n]
                for k in range(n):
                    row[k] *= factors[k]
        kinematic_half_step(half, position, director, velocity, omega, start, n)
        _clamp_values(position, director, base_positions, base_directors, rod, start)
        # _zeroed_out_external_forces_and_torques
        _scale(external_forces, 0.0, start, start + n + 1, zero=True)
        _scale(external_torques, 0.0, start, start + n, zero=True)


@numba.njit(cache=True, inline="always")  # type: ignore[misc]
def _add_scaled(
    target: NDArray[np.float64],
    factor: float,
    source: NDArray[np.float64],
    start: int,
    stop: int,
) -> None:
    """``target[:, start:stop] += factor * source[:, start:stop]``, row by row on
    contiguous views (loops the compiler vectorises; the same operations per value)."""
    for i in range(3):
        row = target[i, start:stop]
        other = source[i, start:stop]
        for k in range(row.shape[0]):
            row[k] += factor * other[k]


@numba.njit(cache=True, inline="always")  # type: ignore[misc]
def _scale(
    target: NDArray[np.float64], factor: float, start: int, stop: int, zero: bool = False
) -> None:
    """``target[:, start:stop] *= factor``, or ``= 0.0`` with ``zero``."""
    for i in range(3):
        row = target[i, start:stop]
        for k in range(row.shape[0]):
            if zero:
                row[k] = 0.0
            else:
                row[k] *= factor


@numba.njit(cache=True, inline="always")  # type: ignore[misc]
def _clamp_values(
    position: NDArray[np.float64],
    director: NDArray[np.float64],
    base_positions: NDArray[np.float64],
    base_directors: NDArray[np.float64],
    rod: int,
    start: int,
) -> None:
    for i in range(3):
        position[i, start] = base_positions[i, rod]
        for j in range(3):
            director[i, j, start] = base_directors[i, j, rod]


@numba.njit(cache=True, inline="always")  # type: ignore[misc]
def _dampen_by_dilatation(
    omega: NDArray[np.float64],
    rotational_damping: NDArray[np.float64],
    dilatation: NDArray[np.float64],
    start: int,
    n: int,
) -> None:
    """``omega *= rotational_damping ** dilatation`` (the reference damper's
    ``np.power``). ``pow`` is the costliest call of a substep; equal bases of one element
    (d1 and d2 of a round rod) give equal powers, so they are computed once."""
    for k in range(start, start + n):
        e = dilatation[k]
        base0 = rotational_damping[0, k]
        base1 = rotational_damping[1, k]
        base2 = rotational_damping[2, k]
        power0 = base0**e
        power1 = power0 if base1 == base0 else base1**e
        power2 = power1 if base2 == base1 else base2**e
        omega[0, k] *= power0
        omega[1, k] *= power1
        omega[2, k] *= power2


@numba.njit(cache=True)  # type: ignore[misc]
def _fused_serial(
    n_substeps: int,
    dt: np.float64,
    starts: NDArray[np.int64],
    n: int,
    arrays: tuple[NDArray[np.float64], ...],
    translational_damping: float,
    damping_by_dilatation: bool,
    has_applied_forces: bool,
    scratch_elements: NDArray[np.float64],
    scratch_voronoi: NDArray[np.float64],
) -> None:
    """:func:`_advance_rod` for every rod of the block, in turn, on the calling thread."""
    n_rods = starts.shape[0]
    for rod in range(n_rods):
        _advance_rod(
            n_substeps,
            dt,
            rod,
            starts[rod],
            n,
            rod == 0,
            rod == n_rods - 1,
            arrays,
            translational_damping,
            damping_by_dilatation,
            has_applied_forces,
            scratch_elements[rod],
            scratch_voronoi[rod],
        )


@numba.njit(cache=True, parallel=True)  # type: ignore[misc]
def _fused_parallel(
    n_substeps: int,
    dt: np.float64,
    starts: NDArray[np.int64],
    n: int,
    arrays: tuple[NDArray[np.float64], ...],
    translational_damping: float,
    damping_by_dilatation: bool,
    has_applied_forces: bool,
    scratch_elements: NDArray[np.float64],
    scratch_voronoi: NDArray[np.float64],
) -> None:
    """:func:`_fused_serial` with the rods shared among the calling thread's
    ``numba.get_num_threads()`` threads (one fork and join per call; each rod's
    arithmetic is the same, so are its bits)."""
    n_rods = starts.shape[0]
    for rod in numba.prange(n_rods):
        _advance_rod(
            n_substeps,
            dt,
            rod,
            starts[rod],
            n,
            rod == 0,
            rod == n_rods - 1,
            arrays,
            translational_damping,
            damping_by_dilatation,
            has_applied_forces,
            scratch_elements[rod],
            scratch_voronoi[rod],
        )


def _check_fused_version() -> None:
    if PYELASTICA_VERSION not in FUSED_PYELASTICA_VERSIONS:
        raise PhysicsBackendError(
            f"physics_backend='fused' supports PyElastica {FUSED_PYELASTICA_VERSIONS}, "
            f"found {PYELASTICA_VERSION}: its private kernels may differ. Pass "
            "physics_backend='pyelastica' (gym.make(..., physics_backend='pyelastica')) "
            "to step with PyElastica's own stepper."
        )


# -- threads -----------------------------------------------------------------------------

ARMS_PER_THREAD = 4
"""The default thread count gives every thread at least this many arms."""


def physics_thread_limit() -> int:
    """The most threads the fused backend may use: numba's ``NUMBA_NUM_THREADS`` (every
    core unless that environment variable says less; fixed when numba is imported)."""
    return int(numba.config.NUMBA_NUM_THREADS)  # type: ignore[attr-defined]


def default_physics_threads(n_arms: int) -> int:
    """The thread count ``physics_threads=None`` chooses for a block of ``n_arms`` arms.

    The rule: one thread per :data:`ARMS_PER_THREAD` arms (so 1 for the single env and
    blocks of fewer than 8 arms), at most the cores this process is meant to use:
    ``numba.get_num_threads()`` of the calling thread (every core unless
    ``NUMBA_NUM_THREADS`` or ``numba.set_num_threads`` says less) and
    ``OMP_NUM_THREADS`` if it is set (Ray sets it to a task's CPUs). Inside a worker
    process of ``multiprocessing`` (a process pool, ``SubprocVecEnv``), where the pool
    already spreads work over the cores (and numba's OpenMP threads are not safe in a
    forked child), it is 1. SB3 steps the envs and updates the networks
    in turn, not at once, so a training process gives the physics every core while
    torch waits.

    One thread runs a serial build that never starts numba's thread pool. That matters
    because numba's OpenMP layer is not fork-safe: a forked child of a process that ran
    a threaded block must stay on one thread (the default in a child).
    """
    import multiprocessing
    import os

    if multiprocessing.parent_process() is not None:
        return 1
    limit = numba.get_num_threads()
    omp = os.environ.get("OMP_NUM_THREADS", "")
    if omp.isdigit() and int(omp) > 0:
        limit = min(limit, int(omp))
    return max(1, min(limit, n_arms // ARMS_PER_THREAD))


def resolve_physics_threads(physics_threads: int | None, n_arms: int) -> int:
    """``physics_threads``, checked, or :func:`default_physics_threads` for None.

    Raises:
        ValueError: not a positive integer, or above :func:`physics_thread_limit`.
    """
    if physics_threads is None:
        return default_physics_threads(n_arms)
    if (
        not isinstance(physics_threads, int | np.integer)
        or isinstance(physics_threads, bool)
        or physics_threads < 1
    ):
        raise ValueError(
            f"physics_threads must be a positive integer or None, got {physics_threads!r}"
        )
    limit = physics_thread_limit()
    if physics_threads > limit:
        raise ValueError(
            f"physics_threads={physics_threads} is above numba's thread limit "
            f"NUMBA_NUM_THREADS={limit} (set that environment variable before numba is "
            "imported to allow more)"
        )
    return int(physics_threads)


# -- the simulator ---------------------------------------------------------------------


class ArmSimulator:
    """``n_arms`` independent clamped rods (Table I) integrated as one PyElastica system.

    PyElastica puts rods of the exact ``CosseratRod`` type into one memory block at
    ``finalize()``; this class then registers ONE boundary condition, ONE damper and
    ONE load operator acting on the whole block instead of one of each per rod, which
    removes most of the per-rod Python dispatch. Each arm's trajectory equals a
    :class:`PlainPyElasticaArm` with the same torques (the block kernels are
    element-wise the same arithmetic; ghost nodes and elements between rods get zero
    loads). ``config.physics_backend`` chooses how the block is stepped (module
    docstring).

    The fused backend runs each rod's substeps on that rod's own columns and shares
    the rods among ``physics_threads`` threads; every rod's arithmetic is the same on
    any number of threads, so the results are bitwise equal to one thread's.

    Args:
        config: the rod's physical and numerical parameters (shared by all arms).
        n_arms: number of arms K (1 for the single env).
        physics_threads: threads of the fused backend (the reference backend ignores
            it). None: :func:`default_physics_threads` (1 below 8 arms and in a pool
            worker, one per 4 arms up to every core otherwise). At most
            ``NUMBA_NUM_THREADS``. It changes the speed, never the results.

    Raises:
        ValueError: ``n_arms`` is not a positive integer, or ``physics_threads`` is not
            a positive integer no larger than ``NUMBA_NUM_THREADS``.
        PhysicsBackendError: ``physics_backend="fused"`` with a PyElastica version or
            memory-block layout the fused code does not know.
    """

    def __init__(
        self, config: RodConfig, n_arms: int = 1, physics_threads: int | None = None
    ) -> None:
        if not isinstance(n_arms, int) or isinstance(n_arms, bool) or n_arms < 1:
            raise ValueError(f"n_arms must be a positive integer, got {n_arms!r}")
        self.config = config
        self.n_arms = n_arms
        self.physics_threads = resolve_physics_threads(physics_threads, n_arms)
        """Threads the fused backend steps the block with (the reference uses one)."""
        self.backend = config.physics_backend
        if self.backend == "fused":
            _check_fused_version()
        n = config.n_elements
        block, starts, stride = self._build_block()
        self._attach_operators(block, starts, stride)

        self._stepper = ea.PositionVerlet()
        self._dt = np.float64(config.time_step_s)
        self._time = np.float64(0.0)
        self._fused_arguments = self._fused_argument_tuple() if self.backend == "fused" else ()
        self._substeps_since_reset = np.zeros(n_arms, dtype=np.int64)
        # arm clocks as PyElastica's stepper accumulates them (two half steps per
        # substep), so that times match to the last bit
        self._clock = np.zeros(1)
        self._initial = tuple(array.copy() for array in self._state_arrays())
        nodes = np.array(config.tracking_nodes())
        self._tracking_nodes = starts[:, None] + nodes[None, :]
        self._tracking_elements = starts[:, None] + np.maximum(nodes - 1, 0)[None, :]
        self._all_nodes = starts[:, None] + np.arange(n + 1)[None, :]
        self._all_elements = starts[:, None] + np.arange(n)[None, :]

    def _build_block(self) -> tuple[Any, NDArray[np.int64], int]:
        """The rods in one finalized collection: their memory block, each rod's first
        node (and element) in it, and the stride between rods (layout checked)."""
        config, n_arms, n = self.config, self.n_arms, self.config.n_elements
        self._collection = _ArmCollection()
        self.rods = [_straight_rod(config) for _ in range(n_arms)]
        for rod in self.rods:
            self._collection.append(rod)
        self._collection.finalize()
        blocks = list(self._collection.final_systems())
        if len(blocks) != 1 or getattr(blocks[0], "n_rods", None) != n_arms:
            raise PhysicsBackendError(
                "PyElastica did not put the arms into one memory block; "
                f"got systems {[type(b).__name__ for b in blocks]}"
            )
        block: Any = blocks[0]
        self._block = block
        # Layout of PyElastica 1.0.0 straight-rod blocks: rod k starts at node and
        # element k * (n + 2) (one ghost node and two ghost elements between rods).
        stride = n + 2
        starts = np.arange(n_arms) * stride
        if not (
            np.array_equal(block.start_idx_in_rod_nodes, starts)
            and np.array_equal(block.start_idx_in_rod_elems, starts)
            and np.array_equal(np.asarray(block.system_idx_list), np.arange(n_arms))
            and block.n_elems == n_arms * stride - 2
        ):
            raise PhysicsBackendError(
                f"unexpected PyElastica {PYELASTICA_VERSION} memory-block layout: rod starts "
                f"{list(block.start_idx_in_rod_nodes)} (nodes), "
                f"{list(block.start_idx_in_rod_elems)} (elements), expected {list(starts)}; "
                "the block operators of both backends assume that layout"
            )
        self._node_slices = [slice(s, s + n + 1) for s in starts]
        self._element_slices = [slice(s, s + n) for s in starts]
        return block, starts, stride

    def _attach_operators(self, block: Any, starts: NDArray[np.int64], stride: int) -> None:
        """The block's loads, clamp and damper (and the tip payload), registered as
        ONE operator each on the collection, and their values applied at t = 0."""
        config, n_arms, n = self.config, self.n_arms, self.config.n_elements
        # Loads: a (3, K * stride) buffer whose first n_elems columns are block-shaped;
        # element_torques is a (K, 3, n) view of its non-ghost columns.
        torque_buffer = np.zeros((3, n_arms * stride))
        block_torques = torque_buffer[:, : block.n_elems]
        self.element_torques: NDArray[np.float64] = torque_buffer.reshape(3, n_arms, stride)[
            :, :, :n
        ].transpose(1, 0, 2)
        """Element torques (K, 3, n_elements) [N*m], material frame; rewrite in place."""
        block_forces: NDArray[np.float64] | None = None
        if config.gravity:
            block_forces = np.zeros((3, block.n_nodes))
            for rod, rod_nodes in zip(self.rods, self._node_slices, strict=True):
                block_forces[2, rod_nodes] = -GRAVITY_M_PER_S2 * rod.mass

        self._clamp = _BlockClampedBases(block, n_arms, stride)
        self._damper = _BlockDamper(block, self.rods, self._element_slices, config)
        if config.tip_mass_kg > 0:
            # after the damper, which keeps the bare rod's coefficients
            tips = starts + n
            block.mass[tips] += config.tip_mass_kg
            if block_forces is not None:
                block_forces[2, tips] -= GRAVITY_M_PER_S2 * config.tip_mass_kg
        self._loads = _BlockLoads(block, block_torques, block_forces)
        collection = self._collection
        # The stepper calls constrain_values, then synchronize (loads), then
        # constrain_rates followed by damping, as for per-rod operators.
        self._operator_labels = [
            _register(collection._feature_group_constrain_values, self._clamp.constrain_values),
            _register(collection._feature_group_constrain_rates, self._clamp.constrain_rates),
            _register(collection._feature_group_damping, self._damper.dampen_rates),
            _register(collection._feature_group_synchronize, self._loads.apply_loads),
        ]
        # as Constraints._finalize_constraints does at t = 0
        collection.constrain_values(np.float64(0.0))
        collection.constrain_rates(np.float64(0.0))

    def _fused_argument_tuple(self) -> tuple[Any, ...]:
        """The arguments of ``_fused_serial`` after ``n_substeps, dt`` (the block's
        arrays as views, not copies: the block keeps owning the state)."""
        block = self._block
        forces = self._loads.forces
        n = self.config.n_elements
        arrays = (
            block.position_collection,
            block.director_collection,
            block.velocity_collection,
            block.omega_collection,
            block.acceleration_collection,
            block.alpha_collection,
            block.volume,
            block.lengths,
            block.tangents,
            block.radius,
            block.rest_lengths,
            block.rest_voronoi_lengths,
            block.dilatation,
            block.voronoi_dilatation,
            block.sigma,
            block.rest_sigma,
            block.shear_matrix,
            block.internal_stress,
            block.internal_forces,
            block.bend_matrix,
            block.rest_kappa,
            block.kappa,
            block.mass_second_moment_of_inertia,
            block.internal_couple,
            block.dilatation_rate,
            block.internal_torques,
            block.mass,
            block.inv_mass_second_moment_of_inertia,
            block.external_forces,
            block.external_torques,
            self._clamp.positions,
            self._clamp.directors,
            self._damper.rotational,
            self._loads.torques,
            forces if forces is not None else np.zeros((3, 0)),
        )
        return (
            self._clamp.nodes,  # rod k's first node, element and Voronoi point
            n,
            arrays,
            self._damper.translational,
            self._damper.by_dilatation,
            forces is not None,
            # per-rod scratch, so that threads never share one
            np.zeros((self.n_arms, 3, n)),
            np.zeros((self.n_arms, 4, n - 1)),
        )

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
        if self.backend == "fused" and self.physics_threads == 1:
            _fused_serial(n_substeps, self._dt, *self._fused_arguments)
        elif self.backend == "fused":
            # numba's thread count belongs to the calling thread: set it for this call
            previous = numba.get_num_threads()
            numba.set_num_threads(self.physics_threads)
            try:
                _fused_parallel(n_substeps, self._dt, *self._fused_arguments)
            finally:
                numba.set_num_threads(previous)
        else:
            # extend_stepper_interface's do_step is broken in 1.0.0: call step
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
        """Tracking-point poses and rates of every arm.

        Returns:
            positions (K, 6, 3) [m], orientations (K, 6, 3, 3) (columns d1, d2, d3, lab
            frame), velocities (K, 6, 3) [m/s], angular velocities (K, 6, 3) [rad/s]
            (material frame). The orientation of a tracking point is that of the element
            just below its node (element 0 for the base).
        """
        block = self._block
        nodes, elements = self._tracking_nodes, self._tracking_elements
        positions = block.position_collection[:, nodes].transpose(1, 2, 0).copy()
        # director rows are d1, d2, d3; R has them as columns
        orientations = block.director_collection[:, :, elements].transpose(2, 3, 1, 0).copy()
        velocities = block.velocity_collection[:, nodes].transpose(1, 2, 0).copy()
        omegas = block.omega_collection[:, elements].transpose(1, 2, 0).copy()
        return positions, orientations, velocities, omegas

    def centreline(self, arm: int) -> NDArray[np.float64]:
        """(n_elements + 1, 3) node positions of one arm [m] (a view: copy to keep)."""
        return self.rods[arm].position_collection.T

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


# -- the rod as a PyElastica user sets it up ----------------------------------------------


class PlainPyElasticaArm:
    """One clamped Table I rod with PyElastica's own per-rod operators.

    ``OneEndFixedBC``, ``AnalyticalLinearDamper`` and a forcing that adds
    :attr:`element_torques` (and gravity), stepped by ``PositionVerlet().step``: what a
    user of PyElastica writes. The benchmark's baseline and the tests' oracle for
    :class:`ArmSimulator`.

    Args:
        config: the rod (``physics_backend`` is ignored: this is PyElastica alone).
    """

    def __init__(self, config: RodConfig) -> None:
        self.config = config
        n = config.n_elements
        self.element_torques = np.zeros((3, n))
        """Element torques (3, n_elements) [N*m], material frame; rewrite in place."""
        collection = _ArmCollection()
        rod = _straight_rod(config)
        collection.append(rod)
        collection.constrain(rod).using(
            ea.OneEndFixedBC, constrained_position_idx=(0,), constrained_director_idx=(0,)
        )
        if config.damping_model == "analytical_linear":
            damping = {"damping_constant": config.damping_constant}
        else:
            damping = {"uniform_damping_constant": config.damping_constant}
        collection.dampen(rod).using(
            ea.AnalyticalLinearDamper, time_step=config.time_step_s, **damping
        )
        gravity_forces = np.zeros((3, n + 1)) if config.gravity else None
        collection.add_forcing_to(rod).using(
            _AppliedLoads, torques=self.element_torques, forces=gravity_forces
        )
        collection.finalize()
        # after finalize the rod arrays are views into the memory block: the gravity
        # load uses the final masses
        if gravity_forces is not None:
            gravity_forces[2] = -GRAVITY_M_PER_S2 * rod.mass
        if config.tip_mass_kg > 0:
            # the damper computed its coefficients from the bare rod at finalize
            rod.mass[-1] += config.tip_mass_kg
            if gravity_forces is not None:
                gravity_forces[2, -1] -= GRAVITY_M_PER_S2 * config.tip_mass_kg
        self.rod = rod
        self._collection = collection
        self._stepper = ea.PositionVerlet()
        self._dt = np.float64(config.time_step_s)
        self.time_s = 0.0

    def advance(self, n_substeps: int) -> None:
        """Integrate ``n_substeps`` PositionVerlet steps of dt with the current torques."""
        step = self._stepper.step
        time = np.float64(self.time_s)
        for _ in range(n_substeps):
            time = step(self._collection, time, self._dt)
        self.time_s = float(time)

    def state(self) -> RodState:
        rod = self.rod
        return RodState(
            positions_m=rod.position_collection.copy(),
            directors=rod.director_collection.copy(),
            velocities_m_per_s=rod.velocity_collection.copy(),
            omegas_rad_per_s=rod.omega_collection.copy(),
        )


def bare_pyelastica_loop(config: RodConfig, n_substeps: int, torque: float = 1.0) -> float:
    """Time a plain PyElastica loop of the same rod (no env): seconds per substep.

    The rod of :class:`PlainPyElasticaArm` with a constant uniform torque density
    ``torque`` [N*m/m] about d1; used by ``softarm bench env`` as the baseline.
    """
    arm = PlainPyElasticaArm(config)
    arm.element_torques[0] = torque * config.element_length_m
    start = _time.perf_counter()
    arm.advance(n_substeps)
    return (_time.perf_counter() - start) / n_substeps
