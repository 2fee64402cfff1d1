"""The fused backend's kernels against the PyElastica kernels they replace, to the bit.

Inputs are a real multi-rod memory block (ghost nodes and elements between rods) in a
bent, moving state, so that every term of the rod equations is non-trivial. Our kernels
run rod by rod on each rod's own columns; PyElastica's run on the whole block; every
rod column must agree to the bit (compared as bit patterns, so even the sign of a zero
counts). Ghost columns are not compared: nothing reads them.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from elastica.rod.cosserat_rod import (
    _compute_internal_forces,
    _compute_internal_torques,
    _update_accelerations,
)
from elastica.rod.data_structures import overload_operator_kinematic_numba

from soft_shape_envs import cosserat_kernels
from soft_shape_envs.config import RodConfig
from soft_shape_envs.physics import ArmSimulator

STATE = (
    "position_collection",
    "director_collection",
    "velocity_collection",
    "omega_collection",
    "lengths",
    "tangents",
    "radius",
    "dilatation",
    "voronoi_dilatation",
    "sigma",
    "internal_stress",
    "internal_forces",
    "kappa",
    "internal_couple",
    "dilatation_rate",
    "internal_torques",
    "acceleration_collection",
    "alpha_collection",
)


RODS_N = 10


@pytest.fixture(scope="module")
def moving_block() -> Any:
    """Three bent, moving rods of 10 elements in one block (after 0.2 s of torques)."""
    sim = ArmSimulator(RodConfig(n_elements=RODS_N, gravity=True), 3)
    rng = np.random.default_rng(0)
    sim.element_torques[...] = rng.uniform(-300.0, 300.0, sim.element_torques.shape) * 0.1
    sim.element_torques[:, 2] = 0.5  # some twist too
    sim.advance(2000)
    block = sim._block
    # rates and stretch far from rest, so that every term of the equations matters
    # at the last bit (a tiny term would hide a rounding change in it)
    block.velocity_collection[...] += rng.normal(0.0, 2.0, block.velocity_collection.shape)
    block.omega_collection[...] += rng.normal(0.0, 20.0, block.omega_collection.shape)
    block.position_collection[...] *= rng.uniform(0.9, 1.1, block.position_collection.shape)
    assert np.abs(block.omega_collection).max() > 0.05  # it moves
    assert np.abs(block.kappa).max() > 0.1  # it is bent
    return block


def _copy(block: Any) -> dict[str, np.ndarray]:
    return {name: getattr(block, name).copy() for name in STATE}


def _restore(block: Any, saved: dict[str, np.ndarray]) -> None:
    for name, value in saved.items():
        getattr(block, name)[...] = value


def _rod_columns(block: Any, name: str) -> np.ndarray:
    """The columns of every rod of a block array (nodes, elements or Voronoi points by
    its last axis), without the ghost columns between rods."""
    size = getattr(block, name).shape[-1]
    n_rods = len(block.start_idx_in_rod_nodes)
    per_rod = {block.n_nodes: RODS_N + 1, block.n_elems: RODS_N, block.n_voronoi: RODS_N - 1}
    columns = [np.arange(s, s + per_rod[size]) for s in block.start_idx_in_rod_nodes]
    assert len(columns) == n_rods
    return np.concatenate(columns)


def _each_rod(kernel: Any) -> Any:
    """Call ``kernel(block, start, n, block_start, block_end)`` for every rod."""

    def run(block: Any) -> None:
        starts = block.start_idx_in_rod_nodes
        for r, start in enumerate(starts):
            kernel(block, int(start), RODS_N, r == 0, r == len(starts) - 1)

    return run


def _run_both(block: Any, ours: Any, theirs: Any) -> None:
    """Run each kernel from the same state; every rod column of every state array must
    agree to the bit."""
    start = _copy(block)
    theirs(block)
    expected = _copy(block)
    _restore(block, start)
    ours(block)
    got = _copy(block)
    _restore(block, start)
    changed = [name for name in STATE if not np.array_equal(start[name], expected[name])]
    assert changed, "the reference kernel changed nothing: the comparison would be vacuous"
    for name in STATE:
        columns = _rod_columns(block, name)
        bits_got = got[name][..., columns].view(np.uint64)
        bits_expected = expected[name][..., columns].view(np.uint64)
        np.testing.assert_array_equal(bits_got, bits_expected, err_msg=name)


def _force_arguments(b: Any) -> tuple[Any, ...]:
    return (
        b.position_collection,
        b.volume,
        b.lengths,
        b.tangents,
        b.radius,
        b.rest_lengths,
        b.rest_voronoi_lengths,
        b.dilatation,
        b.voronoi_dilatation,
        b.director_collection,
        b.sigma,
        b.rest_sigma,
        b.shear_matrix,
        b.internal_stress,
        b.internal_forces,
    )


def _torque_arguments(b: Any) -> tuple[Any, ...]:
    return (
        b.position_collection,
        b.velocity_collection,
        b.tangents,
        b.lengths,
        b.rest_lengths,
        b.director_collection,
        b.rest_voronoi_lengths,
        b.bend_matrix,
        b.rest_kappa,
        b.kappa,
        b.voronoi_dilatation,
        b.mass_second_moment_of_inertia,
        b.omega_collection,
        b.internal_stress,
        b.internal_couple,
        b.dilatation,
        b.dilatation_rate,
        b.internal_torques,
    )


def test_kinematic_half_step_is_pyelastica_to_the_bit(moving_block):
    prefac = np.float64(0.5e-4)

    def arguments(b: Any) -> tuple[Any, ...]:
        return (
            prefac,
            b.position_collection,
            b.director_collection,
            b.velocity_collection,
            b.omega_collection,
        )

    _run_both(
        moving_block,
        _each_rod(
            lambda b, start, n, first, last: cosserat_kernels.kinematic_half_step(
                *arguments(b), start, n
            )
        ),
        lambda b: overload_operator_kinematic_numba(*arguments(b)),
    )


def test_internal_forces_are_pyelastica_to_the_bit(moving_block):
    scratch = np.zeros((3, RODS_N))
    _run_both(
        moving_block,
        _each_rod(
            lambda b, start, n, first, last: cosserat_kernels.internal_forces(
                *_force_arguments(b), start, n, last, scratch
            )
        ),
        lambda b: _compute_internal_forces(*_force_arguments(b), b.ghost_elems_idx),
    )


def test_internal_torques_are_pyelastica_to_the_bit(moving_block):
    scratch_voronoi = np.zeros((4, RODS_N - 1))
    scratch_elements = np.zeros((3, RODS_N))
    # torques read what the force kernel leaves (geometry, dilatations, stresses)
    _compute_internal_forces(*_force_arguments(moving_block), moving_block.ghost_elems_idx)
    _run_both(
        moving_block,
        _each_rod(
            lambda b, start, n, first, last: cosserat_kernels.internal_torques(
                *_torque_arguments(b), start, n, first, last, scratch_voronoi, scratch_elements
            )
        ),
        lambda b: _compute_internal_torques(*_torque_arguments(b), b.ghost_voronoi_idx),
    )


def test_accelerations_are_pyelastica_to_the_bit(moving_block):
    rng = np.random.default_rng(1)
    moving_block.external_forces[...] = rng.normal(size=moving_block.external_forces.shape)
    moving_block.external_torques[...] = rng.normal(size=moving_block.external_torques.shape)

    def arguments(b: Any) -> tuple[Any, ...]:
        return (
            b.acceleration_collection,
            b.internal_forces,
            b.external_forces,
            b.mass,
            b.alpha_collection,
            b.inv_mass_second_moment_of_inertia,
            b.internal_torques,
            b.external_torques,
            b.dilatation,
        )

    try:
        _run_both(
            moving_block,
            _each_rod(
                lambda b, start, n, first, last: cosserat_kernels.accelerations(
                    *arguments(b), start, n
                )
            ),
            lambda b: _update_accelerations(*arguments(b)),
        )
    finally:
        moving_block.external_forces[...] = 0.0
        moving_block.external_torques[...] = 0.0


def test_rod_ends_match_the_block_kernels_to_the_sign_of_zero():
    """At rest the internal forces are zeros, and the sign of each zero shows how a rod
    end was computed: PyElastica's block difference gives ``-x`` (a negative zero) at the
    block's last node and ``0.0 - x`` (a positive one) at the other rods' last nodes."""
    sim = ArmSimulator(RodConfig(n_elements=RODS_N), 3)
    block = sim._block
    start = _copy(block)
    _compute_internal_forces(*_force_arguments(block), block.ghost_elems_idx)
    expected = block.internal_forces.copy()
    _restore(block, start)
    scratch = np.zeros((3, RODS_N))
    _each_rod(
        lambda b, start, n, first, last: cosserat_kernels.internal_forces(
            *_force_arguments(b), start, n, last, scratch
        )
    )(block)
    columns = _rod_columns(block, "internal_forces")
    assert (expected[:, columns] == 0.0).all()
    negative = np.signbit(expected[:, columns])
    assert negative[:, -1].all() and not negative[:, :-1].any()  # the case this test is for
    np.testing.assert_array_equal(np.signbit(block.internal_forces[:, columns]), negative)
