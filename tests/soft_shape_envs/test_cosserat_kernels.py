"""The fused backend's kernels against the PyElastica kernels they replace, to the bit.

Inputs are a real multi-rod memory block (ghost nodes and elements between rods) in a
bent, moving state, so that every term of the rod equations is non-trivial.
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


@pytest.fixture(scope="module")
def moving_block() -> Any:
    """Three bent, moving rods of 10 elements in one block (after 0.2 s of torques)."""
    sim = ArmSimulator(RodConfig(n_elements=10, gravity=True), 3)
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


def _run_both(block: Any, ours: Any, theirs: Any) -> None:
    """Run each kernel from the same state; every state array must agree to the bit."""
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
        np.testing.assert_array_equal(got[name], expected[name], err_msg=name)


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
        b.ghost_elems_idx,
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
        b.ghost_voronoi_idx,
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
        lambda b: cosserat_kernels.kinematic_half_step(*arguments(b)),
        lambda b: overload_operator_kinematic_numba(*arguments(b)),
    )


def test_internal_forces_are_pyelastica_to_the_bit(moving_block):
    scratch = np.zeros((3, moving_block.n_elems))
    _run_both(
        moving_block,
        lambda b: cosserat_kernels.internal_forces(*_force_arguments(b), scratch),
        lambda b: _compute_internal_forces(*_force_arguments(b)),
    )


def test_internal_torques_are_pyelastica_to_the_bit(moving_block):
    scratch_voronoi = np.zeros((4, moving_block.n_elems - 1))
    scratch_elements = np.zeros((3, moving_block.n_elems))
    # torques read what the force kernel leaves (geometry, dilatations, stresses)
    _compute_internal_forces(*_force_arguments(moving_block))
    _run_both(
        moving_block,
        lambda b: cosserat_kernels.internal_torques(
            *_torque_arguments(b), scratch_voronoi, scratch_elements
        ),
        lambda b: _compute_internal_torques(*_torque_arguments(b)),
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
            lambda b: cosserat_kernels.accelerations(*arguments(b)),
            lambda b: _update_accelerations(*arguments(b)),
        )
    finally:
        moving_block.external_forces[...] = 0.0
        moving_block.external_torques[...] = 0.0
