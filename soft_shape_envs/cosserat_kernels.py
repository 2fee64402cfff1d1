"""Allocation-free numba kernels of PyElastica 1.0.0's Cosserat-rod substep, one rod at a time.

PyElastica's kernels (``elastica.rod.cosserat_rod``, ``elastica.rod.data_structures``)
build every intermediate quantity as a new array: about forty allocations and passes
over the memory block per substep, which is where a fused substep of many rods spends
its time. These kernels compute the same quantities element by element into the
block's own arrays and a few small scratch arrays allocated once.

Each kernel works on ONE rod of a memory block: its columns ``start`` (first node,
first element and first Voronoi point) to ``start + n`` (nodes), ``start + n - 1``
(elements) and ``start + n - 2`` (Voronoi points). Rods of a block are independent
within a substep, so a rod can run all the substeps of a control step on its own
columns (its working set stays in the core's cache) and rods can run on different
threads. Ghost columns between rods are neither read nor written: in PyElastica's block
kernels they feed nothing into a rod's columns (they are zeroed before every difference
and every quadrature), so leaving them alone changes no rod's bits.

Each kernel performs the floating-point operations of its PyElastica counterpart in the
same order (sums accumulated from 0.0 in the same index order, products and quotients
associated as PyElastica writes them), including what a ghost neighbour contributes at
a rod's ends: ``0.0 - x`` after a ghost column and ``0.5 * (0.0 + x)`` in the
trapezoid, where the block kernel meets a zeroed ghost, but ``-x`` and ``0.5 * x`` at
the ends of the block itself (``block_start`` / ``block_end``); the two differ in the
sign of a zero result. So every rod column is bitwise equal to PyElastica's;
``tests/soft_shape_envs/test_cosserat_kernels.py`` holds every kernel against the kernel
it replaces on a multi-rod block. They work on plain arrays in PyElastica's memory-block
layout (``(3, N)`` vectors, ``(3, 3, E)`` matrices) and import nothing from PyElastica.

Arguments: ``start`` is the rod's first column, ``n`` its number of elements. The
kernels are inlined into their numba callers (``inline="always"``: measured a few per
cent faster in the fused rod step) and can be called from Python as well.
"""

from __future__ import annotations

from math import acos, cos, pi, sin, sqrt

import numba
import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


@numba.njit(cache=True, inline="always")  # type: ignore[misc]
def kinematic_half_step(
    prefac: np.float64,
    position: F64,
    director: F64,
    velocity: F64,
    omega: F64,
    start: int,
    n: int,
) -> None:
    """``x += prefac v`` and ``Q <- R(prefac omega) Q`` (Rodrigues), in place.

    PyElastica: ``overload_operator_kinematic_numba``.
    """
    for i in range(3):
        for k in range(start, start + n + 1):
            position[i, k] += prefac * velocity[i, k]
    for k in range(start, start + n):
        v0 = omega[0, k]
        v1 = omega[1, k]
        v2 = omega[2, k]
        theta = sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        v0 /= theta + 1e-14
        v1 /= theta + 1e-14
        v2 /= theta + 1e-14
        theta *= prefac
        u_prefix = sin(theta)
        u_sq_prefix = 1.0 - cos(theta)
        r00 = 1.0 - u_sq_prefix * (v1 * v1 + v2 * v2)
        r11 = 1.0 - u_sq_prefix * (v0 * v0 + v2 * v2)
        r22 = 1.0 - u_sq_prefix * (v0 * v0 + v1 * v1)
        r01 = u_prefix * v2 + u_sq_prefix * v0 * v1
        r10 = -u_prefix * v2 + u_sq_prefix * v0 * v1
        r02 = -u_prefix * v1 + u_sq_prefix * v0 * v2
        r20 = u_prefix * v1 + u_sq_prefix * v0 * v2
        r12 = u_prefix * v0 + u_sq_prefix * v1 * v2
        r21 = -u_prefix * v0 + u_sq_prefix * v1 * v2
        for m in range(3):
            d0 = director[0, m, k]
            d1 = director[1, m, k]
            d2 = director[2, m, k]
            # _batch_matmul accumulates from zero over the inner index 0, 1, 2
            director[0, m, k] = ((0.0 + r00 * d0) + r01 * d1) + r02 * d2
            director[1, m, k] = ((0.0 + r10 * d0) + r11 * d1) + r12 * d2
            director[2, m, k] = ((0.0 + r20 * d0) + r21 * d1) + r22 * d2


@numba.njit(cache=True, inline="always")  # type: ignore[misc]
def internal_forces(
    position: F64,
    volume: F64,
    lengths: F64,
    tangents: F64,
    radius: F64,
    rest_lengths: F64,
    rest_voronoi_lengths: F64,
    dilatation: F64,
    voronoi_dilatation: F64,
    director: F64,
    sigma: F64,
    rest_sigma: F64,
    shear_matrix: F64,
    internal_stress: F64,
    forces: F64,
    start: int,
    n: int,
    block_end: bool,
    scratch_elements: F64,
    with_radius: bool = True,
) -> None:
    """Geometry, dilatations, shear/stretch strains and stresses, and the internal
    forces ``Delta(Q^T n / e)`` of one rod.

    PyElastica: ``_compute_internal_forces``. ``scratch_elements``: (3, >= n),
    overwritten. ``with_radius=False`` skips the radius (a square root and two
    divisions per element that nothing in a substep reads): a caller running many
    substeps computes it in the last one only.
    """
    for k in range(start, start + n):
        d0 = 0.0 + (position[0, k + 1] - position[0, k])
        d1 = 0.0 + (position[1, k + 1] - position[1, k])
        d2 = 0.0 + (position[2, k + 1] - position[2, k])
        length = sqrt(d0 * d0 + d1 * d1 + d2 * d2) + 1e-14
        lengths[k] = length
        tangents[0, k] = d0 / length
        tangents[1, k] = d1 / length
        tangents[2, k] = d2 / length
        if with_radius:
            radius[k] = np.sqrt(volume[k] / length / pi)
        dilatation[k] = length / rest_lengths[k]
    for k in range(start, start + n - 1):
        voronoi_length = 0.5 * (lengths[k + 1] + lengths[k])
        voronoi_dilatation[k] = voronoi_length / rest_voronoi_lengths[k]
    for k in range(start, start + n):
        t0 = tangents[0, k]
        t1 = tangents[1, k]
        t2 = tangents[2, k]
        e = dilatation[k]
        for i in range(3):
            qt = ((0.0 + director[i, 0, k] * t0) + director[i, 1, k] * t1) + director[i, 2, k] * t2
            sigma[i, k] = e * qt - (1.0 if i == 2 else 0.0)
        s0 = sigma[0, k] - rest_sigma[0, k]
        s1 = sigma[1, k] - rest_sigma[1, k]
        s2 = sigma[2, k] - rest_sigma[2, k]
        for i in range(3):
            internal_stress[i, k] = (
                (0.0 + shear_matrix[i, 0, k] * s0) + shear_matrix[i, 1, k] * s1
            ) + shear_matrix[i, 2, k] * s2
        n0 = internal_stress[0, k]
        n1 = internal_stress[1, k]
        n2 = internal_stress[2, k]
        for i in range(3):
            lab = ((0.0 + director[0, i, k] * n0) + director[1, i, k] * n1) + director[2, i, k] * n2
            scratch_elements[i, k - start] = lab / e
    _two_point_difference(scratch_elements, n, block_end, forces, start)


@numba.njit(cache=True, inline="always")  # type: ignore[misc]
def internal_torques(
    position: F64,
    velocity: F64,
    tangents: F64,
    lengths: F64,
    rest_lengths: F64,
    director: F64,
    rest_voronoi_lengths: F64,
    bend_matrix: F64,
    rest_kappa: F64,
    kappa: F64,
    voronoi_dilatation: F64,
    mass_second_moment_of_inertia: F64,
    omega: F64,
    internal_stress: F64,
    internal_couple: F64,
    dilatation: F64,
    dilatation_rate: F64,
    torques: F64,
    start: int,
    n: int,
    block_start: bool,
    block_end: bool,
    scratch_voronoi: F64,
    scratch_elements: F64,
) -> None:
    """Curvature, bending/twist couple, dilatation rate and the internal torques of one
    rod.

    PyElastica: ``_compute_internal_torques`` (run after :func:`internal_forces`, which
    leaves the geometry, dilatations and stresses it reads). ``scratch_voronoi``:
    (4, >= n - 1), ``scratch_elements``: (3, >= n), both overwritten.
    """
    n_voronoi = n - 1
    inv_cube = scratch_voronoi[3]
    for j in range(n_voronoi):
        k = start + j
        # kappa = log-rotation from frame k to frame k + 1 / rest Voronoi length
        (a0, a1, a2) = _inv_rotate(director, k)
        rest_length = rest_voronoi_lengths[k]
        kappa0 = a0 / rest_length
        kappa1 = a1 / rest_length
        kappa2 = a2 / rest_length
        kappa[0, k] = kappa0
        kappa[1, k] = kappa1
        kappa[2, k] = kappa2
        b0 = kappa0 - rest_kappa[0, k]
        b1 = kappa1 - rest_kappa[1, k]
        b2 = kappa2 - rest_kappa[2, k]
        for i in range(3):
            internal_couple[i, k] = (
                (0.0 + bend_matrix[i, 0, k] * b0) + bend_matrix[i, 1, k] * b1
            ) + bend_matrix[i, 2, k] * b2
        cube = voronoi_dilatation[k] ** 3
        inv_cube[j] = 1.0 / cube
    # Delta(tau / e_voronoi^3) into scratch_elements
    for i in range(3):
        for j in range(n_voronoi):
            scratch_voronoi[i, j] = internal_couple[i, start + j] * inv_cube[j]
    _two_point_difference(scratch_voronoi, n_voronoi, block_end, scratch_elements, 0)
    # A[(kappa x tau) D / e_voronoi^3]: the trapezoid, added below from scratch_voronoi
    for j in range(n_voronoi):
        k = start + j
        c0, c1, c2 = _cross(
            kappa[0, k],
            kappa[1, k],
            kappa[2, k],
            internal_couple[0, k],
            internal_couple[1, k],
            internal_couple[2, k],
        )
        rest_length = rest_voronoi_lengths[k]
        scratch_voronoi[0, j] = c0 * rest_length * inv_cube[j]
        scratch_voronoi[1, j] = c1 * rest_length * inv_cube[j]
        scratch_voronoi[2, j] = c2 * rest_length * inv_cube[j]
    for j in range(n):
        k = start + j
        rate = (
            (
                (
                    _dot(position, velocity, k, k)
                    + _dot(position, velocity, k + 1, k + 1)
                    - _dot(position, velocity, k, k + 1)
                )
                - _dot(position, velocity, k + 1, k)
            )
            / lengths[k]
            / rest_lengths[k]
        )
        dilatation_rate[k] = rate
        e = dilatation[k]
        # (Q t) x n * rest length
        t0 = tangents[0, k]
        t1 = tangents[1, k]
        t2 = tangents[2, k]
        q0 = ((0.0 + director[0, 0, k] * t0) + director[0, 1, k] * t1) + director[0, 2, k] * t2
        q1 = ((0.0 + director[1, 0, k] * t0) + director[1, 1, k] * t1) + director[1, 2, k] * t2
        q2 = ((0.0 + director[2, 0, k] * t0) + director[2, 1, k] * t1) + director[2, 2, k] * t2
        s0, s1, s2 = _cross(
            q0, q1, q2, internal_stress[0, k], internal_stress[1, k], internal_stress[2, k]
        )
        rest_length = rest_lengths[k]
        # J omega / e, then (J omega / e) x omega and (J omega / e^2) de/dt
        w0 = omega[0, k]
        w1 = omega[1, k]
        w2 = omega[2, k]
        m = mass_second_moment_of_inertia
        jw0 = (((0.0 + m[0, 0, k] * w0) + m[0, 1, k] * w1) + m[0, 2, k] * w2) / e
        jw1 = (((0.0 + m[1, 0, k] * w0) + m[1, 1, k] * w1) + m[1, 2, k] * w2) / e
        jw2 = (((0.0 + m[2, 0, k] * w0) + m[2, 1, k] * w1) + m[2, 2, k] * w2) / e
        l0, l1, l2 = _cross(jw0, jw1, jw2, w0, w1, w2)
        # the trapezoid of the 3D couple at element k: PyElastica's block quadrature
        # takes half of one value at the block's ends and meets a zeroed ghost Voronoi
        # point at the other rod ends
        if j == 0:
            if block_start:
                quad0 = 0.5 * scratch_voronoi[0, 0]
                quad1 = 0.5 * scratch_voronoi[1, 0]
                quad2 = 0.5 * scratch_voronoi[2, 0]
            else:
                quad0 = 0.5 * (scratch_voronoi[0, 0] + 0.0)
                quad1 = 0.5 * (scratch_voronoi[1, 0] + 0.0)
                quad2 = 0.5 * (scratch_voronoi[2, 0] + 0.0)
        elif j == n_voronoi:
            if block_end:
                quad0 = 0.5 * scratch_voronoi[0, j - 1]
                quad1 = 0.5 * scratch_voronoi[1, j - 1]
                quad2 = 0.5 * scratch_voronoi[2, j - 1]
            else:
                quad0 = 0.5 * (0.0 + scratch_voronoi[0, j - 1])
                quad1 = 0.5 * (0.0 + scratch_voronoi[1, j - 1])
                quad2 = 0.5 * (0.0 + scratch_voronoi[2, j - 1])
        else:
            quad0 = 0.5 * (scratch_voronoi[0, j] + scratch_voronoi[0, j - 1])
            quad1 = 0.5 * (scratch_voronoi[1, j] + scratch_voronoi[1, j - 1])
            quad2 = 0.5 * (scratch_voronoi[2, j] + scratch_voronoi[2, j - 1])
        torques[0, k] = (
            ((scratch_elements[0, j] + quad0) + s0 * rest_length) + l0
        ) + jw0 * rate / e
        torques[1, k] = (
            ((scratch_elements[1, j] + quad1) + s1 * rest_length) + l1
        ) + jw1 * rate / e
        torques[2, k] = (
            ((scratch_elements[2, j] + quad2) + s2 * rest_length) + l2
        ) + jw2 * rate / e


@numba.njit(cache=True, inline="always")  # type: ignore[misc]
def accelerations(
    acceleration: F64,
    forces: F64,
    external_forces: F64,
    mass: F64,
    alpha: F64,
    inv_mass_second_moment_of_inertia: F64,
    torques: F64,
    external_torques: F64,
    dilatation: F64,
    start: int,
    n: int,
) -> None:
    """``a = (f + f_ext) / m`` and ``alpha = J^-1 (tau + tau_ext) e`` of one rod.

    PyElastica: ``_update_accelerations``.
    """
    for i in range(3):
        for k in range(start, start + n + 1):
            acceleration[i, k] = (forces[i, k] + external_forces[i, k]) / mass[k]
    inv_j = inv_mass_second_moment_of_inertia
    for k in range(start, start + n):
        tau0 = torques[0, k] + external_torques[0, k]
        tau1 = torques[1, k] + external_torques[1, k]
        tau2 = torques[2, k] + external_torques[2, k]
        e = dilatation[k]
        for i in range(3):
            value = alpha[i, k] * 0.0  # PyElastica zeroes alpha by multiplying
            value += (inv_j[i, 0, k] * tau0) * e
            value += (inv_j[i, 1, k] * tau1) * e
            value += (inv_j[i, 2, k] * tau2) * e
            alpha[i, k] = value


# -- helpers ---------------------------------------------------------------------------


@numba.njit(cache=True, inline="always")  # type: ignore[misc]
def _dot(first: F64, second: F64, k_first: int, k_second: int) -> float:
    """``first[:, k_first] . second[:, k_second]``, accumulated from zero."""
    return (
        (0.0 + first[0, k_first] * second[0, k_second]) + first[1, k_first] * second[1, k_second]
    ) + first[2, k_first] * second[2, k_second]


@numba.njit(cache=True, inline="always")  # type: ignore[misc]
def _cross(
    a0: float, a1: float, a2: float, b0: float, b1: float, b2: float
) -> tuple[float, float, float]:
    return (a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0)


@numba.njit(cache=True)  # type: ignore[misc]
def _two_point_difference(values: F64, n: int, block_end: bool, out: F64, offset: int) -> None:
    """``out[:, offset : offset + n + 1] = Delta(values[:, :n])`` of one rod.

    PyElastica's block kernel differences the whole block after zeroing its ghost
    columns: a rod's first column is ``x - 0.0`` (which is ``x``, bit for bit) and its
    last ``0.0 - x``, except at the block's end, which is ``-x``.
    """
    for i in range(3):
        out[i, offset] = values[i, 0]
        if block_end:
            out[i, offset + n] = -values[i, n - 1]
        else:
            out[i, offset + n] = 0.0 - values[i, n - 1]
        for k in range(1, n):
            out[i, offset + k] = values[i, k] - values[i, k - 1]


@numba.njit(cache=True, inline="always")  # type: ignore[misc]
def _inv_rotate(director: F64, k: int) -> tuple[float, float, float]:
    """Axis-angle vector of the rotation from frame k to frame k + 1 (unscaled).

    PyElastica: ``_inv_rotate``, one column.
    """
    q = director
    m = k + 1
    v0 = (q[2, 0, m] * q[1, 0, k] + q[2, 1, m] * q[1, 1, k] + q[2, 2, m] * q[1, 2, k]) - (
        q[1, 0, m] * q[2, 0, k] + q[1, 1, m] * q[2, 1, k] + q[1, 2, m] * q[2, 2, k]
    )
    v1 = (q[0, 0, m] * q[2, 0, k] + q[0, 1, m] * q[2, 1, k] + q[0, 2, m] * q[2, 2, k]) - (
        q[2, 0, m] * q[0, 0, k] + q[2, 1, m] * q[0, 1, k] + q[2, 2, m] * q[0, 2, k]
    )
    v2 = (q[1, 0, m] * q[0, 0, k] + q[1, 1, m] * q[0, 1, k] + q[1, 2, m] * q[0, 2, k]) - (
        q[0, 0, m] * q[1, 0, k] + q[0, 1, m] * q[1, 1, k] + q[0, 2, m] * q[1, 2, k]
    )
    trace = (
        (q[0, 0, m] * q[0, 0, k] + q[0, 1, m] * q[0, 1, k] + q[0, 2, m] * q[0, 2, k])
        + (q[1, 0, m] * q[1, 0, k] + q[1, 1, m] * q[1, 1, k] + q[1, 2, m] * q[1, 2, k])
        + (q[2, 0, m] * q[2, 0, k] + q[2, 1, m] * q[2, 1, k] + q[2, 2, m] * q[2, 2, k])
    )
    trace = min(trace, 3.0)
    trace = max(trace, -1.0)
    theta = acos(0.5 * trace - 0.5) + 1e-14
    magnitude = -0.5 * theta / sin(theta)
    return (v0 * magnitude, v1 * magnitude, v2 * magnitude)
