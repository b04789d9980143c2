"""Springs and dampers: forces, consistent tangents (central FD on the manifold), energy."""

from __future__ import annotations

import numpy as np
import pytest

from mecano_py import rotations as so3
from mecano_py.elements.springs import (
    AXIAL,
    BUSHING,
    GROUND,
    SpringGroup,
    make_group,
    spring_forces,
    table_array,
)

H = 1e-6


def random_rotations(rng: np.random.Generator, n: int, scale: float = 2.5) -> np.ndarray:
    return so3.exp(rng.normal(size=(n, 3)) * scale / np.sqrt(3))


def perturb(x: np.ndarray, rot: np.ndarray, node: int, dof: int, h: float
            ) -> tuple[np.ndarray, np.ndarray]:
    x, rot = x.copy(), rot.copy()
    if dof < 3:
        x[node, dof] += h
    else:
        e = np.zeros(3)
        e[dof - 3] = h
        rot[node] = rot[node] @ so3.exp(e)
    return x, rot


def fd_stiffness(group: SpringGroup, x, rot, vel) -> np.ndarray:
    """Central differences of the force, columns in element order (x_a, theta_a, x_b, ...)."""
    k = group.size
    out = np.zeros((k, 12, 12))
    for s in range(k):
        for end in range(2):
            node = group.nodes[s, end]
            if node == GROUND:
                continue
            for dof in range(6):
                fp = spring_forces(group, *perturb(x, rot, node, dof, H), vel).force[s]
                fm = spring_forces(group, *perturb(x, rot, node, dof, -H), vel).force[s]
                out[s, :, 6 * end + dof] = (fp - fm) / (2 * H)
    return out


def fd_damping(group: SpringGroup, x, rot, vel) -> np.ndarray:
    k = group.size
    out = np.zeros((k, 12, 12))
    for s in range(k):
        for end in range(2):
            node = group.nodes[s, end]
            if node == GROUND:
                continue
            for dof in range(6):
                vp, vm = vel.copy(), vel.copy()
                vp[node, dof] += H
                vm[node, dof] -= H
                fp = spring_forces(group, x, rot, vp).force[s]
                fm = spring_forces(group, x, rot, vm).force[s]
                out[s, :, 6 * end + dof] = (fp - fm) / (2 * H)
    return out


def fd_energy_gradient(group: SpringGroup, x, rot) -> np.ndarray:
    k = group.size
    out = np.zeros((k, 12))
    for s in range(k):
        for end in range(2):
            node = group.nodes[s, end]
            if node == GROUND:
                continue
            for dof in range(6):
                ep = spring_forces(group, *perturb(x, rot, node, dof, H)).energy[s]
                em = spring_forces(group, *perturb(x, rot, node, dof, -H)).energy[s]
                out[s, 6 * end + dof] = (ep - em) / (2 * H)
    return out


def assert_close(a: np.ndarray, b: np.ndarray, rtol: float = 1e-6) -> None:
    scale = max(float(np.abs(b).max()), 1.0)
    assert np.abs(a - b).max() <= rtol * scale, np.abs(a - b).max() / scale


def mixed_group(rng: np.random.Generator, n: int = 5) -> tuple[SpringGroup, np.ndarray]:
    """Axial, table, bushing and ground springs of all kinds among n nodes."""
    x0 = rng.normal(size=(n, 3))
    nodes = np.array([[0, 1], [1, 2], [2, GROUND], [0, 3], [3, 4], [GROUND, 4], [4, GROUND],
                      [1, 3]])
    kind = np.array([AXIAL, AXIAL, AXIAL, BUSHING, BUSHING, BUSHING, BUSHING, AXIAL])
    k = len(kind)
    stiffness = rng.uniform(1.0, 10.0, size=(k, 6))
    damping = rng.uniform(0.1, 2.0, size=(k, 6))
    offset = random_rotations(rng, k)
    ground = np.full((k, 3), np.nan)
    ground[2] = [3.0, -1.0, 0.5]
    ground[5] = [0.2, 0.1, -0.4]
    rest = np.full(k, np.nan)
    rest[1] = 0.3
    table = table_array([None] * 7 + [[[-0.5, -2.0], [0.0, 0.0], [0.2, 3.0], [1.0, 4.0]]])
    group = make_group(nodes, kind, x0, stiffness=stiffness, damping=damping,
                       rest_length=rest, offset=offset, ground=ground, table=table)
    return group, x0


def moved_state(rng: np.random.Generator, x0: np.ndarray):
    n = x0.shape[0]
    x = x0 + 0.4 * rng.normal(size=(n, 3))
    rot = random_rotations(rng, n)
    vel = rng.normal(size=(n, 6))
    return x, rot, vel


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_tangents_against_central_differences(seed: int) -> None:
    rng = np.random.default_rng(seed)
    group, x0 = mixed_group(rng)
    x, rot, vel = moved_state(rng, x0)
    res = spring_forces(group, x, rot, vel)
    assert_close(res.stiffness, fd_stiffness(group, x, rot, vel))
    assert_close(res.damping, fd_damping(group, x, rot, vel))


@pytest.mark.parametrize("seed", [4, 5])
def test_energy_gradient_is_the_force(seed: int) -> None:
    rng = np.random.default_rng(seed)
    group, x0 = mixed_group(rng)
    x, rot, _ = moved_state(rng, x0)
    res = spring_forces(group, x, rot)
    assert_close(res.force, fd_energy_gradient(group, x, rot))
    # without damping the tangent is symmetric for the axial springs (conservative)
    ax = group.kind == AXIAL
    assert_close(res.stiffness[ax], np.swapaxes(res.stiffness[ax], 1, 2), 1e-12)


def test_symmetric_tangent_at_equilibrium_small_rotation() -> None:
    """At zero force the bushing tangent is B^T K B, symmetric."""
    rng = np.random.default_rng(7)
    group, x0 = mixed_group(rng)
    res = spring_forces(group, x0, np.broadcast_to(np.eye(3), (5, 3, 3)).copy())
    bush = group.kind == BUSHING
    assert np.abs(res.force[bush]).max() < 1e-12
    assert_close(res.stiffness[bush], np.swapaxes(res.stiffness[bush], 1, 2), 1e-12)


def test_axial_spring_analytic() -> None:
    x = np.array([[0.0, 0.0, 0.0], [3.0, 4.0, 0.0]])
    rot = np.broadcast_to(np.eye(3), (2, 3, 3)).copy()
    vel = np.zeros((2, 6))
    vel[1, :3] = [1.0, 2.0, 7.0]
    group = make_group([[0, 1]], [AXIAL], x, stiffness=[[100.0, 0, 0, 0, 0, 0]],
                       damping=[[2.0, 0, 0, 0, 0, 0]], rest_length=[4.0])
    res = spring_forces(group, x, rot, vel)
    e = np.array([0.6, 0.8, 0.0])
    ldot = e @ vel[1, :3]
    n = 100.0 * 1.0 + 2.0 * ldot
    np.testing.assert_allclose(res.force[0, 6:9], n * e)
    np.testing.assert_allclose(res.force[0, :3], -n * e)
    np.testing.assert_allclose(res.force[0, [3, 4, 5, 9, 10, 11]], 0.0)
    assert res.energy[0] == pytest.approx(50.0)
    assert res.strain[0, 0] == pytest.approx(1.0) and res.resultant[0, 0] == pytest.approx(n)
    # static part of the tangent: k e e^T + (N/l)(I - e e^T)
    static = spring_forces(group, x, rot)
    kxx = 100.0 * np.outer(e, e) + 100.0 / 5.0 * (np.eye(3) - np.outer(e, e))
    np.testing.assert_allclose(static.stiffness[0, 6:9, 6:9], kxx)
    np.testing.assert_allclose(static.stiffness[0, :3, 6:9], -kxx)
    np.testing.assert_allclose(res.damping[0, 6:9, 6:9], 2.0 * np.outer(e, e))
    # rest length defaults to the initial distance: unloaded
    free = make_group([[0, 1]], [AXIAL], x, stiffness=[[100.0, 0, 0, 0, 0, 0]])
    assert free.rest_length[0] == pytest.approx(5.0)
    assert np.abs(spring_forces(free, x, rot).force).max() < 1e-12


def test_axial_table_force_slope_energy() -> None:
    table = [[-0.1, -500.0], [0.0, 0.0], [0.1, 800.0]]
    x0 = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    rot = np.broadcast_to(np.eye(3), (2, 3, 3)).copy()
    group = make_group([[0, 1]], [AXIAL], x0, table=table_array([table]))
    for delta, force, slope, energy in [(0.05, 400.0, 8000.0, 0.5 * 0.05 * 400.0),
                                        (-0.05, -250.0, 5000.0, 0.5 * 0.05 * 250.0),
                                        (0.2, 1600.0, 8000.0, 0.5 * 0.2 * 1600.0)]:
        x = x0.copy()
        x[1, 0] += delta
        res = spring_forces(group, x, rot)
        assert res.force[0, 6] == pytest.approx(force)
        assert res.stiffness[0, 6, 6] == pytest.approx(slope)
        assert res.energy[0] == pytest.approx(energy)


def test_table_padding() -> None:
    arr = table_array([[[0, 0], [1, 2]], None, [[0, 0], [1, 1], [2, 5]]])
    assert arr.shape == (3, 3, 2)
    np.testing.assert_allclose(arr[0, 2], [2, 4])
    assert np.isnan(arr[1]).all()
    assert table_array([None, None]) is None
    with pytest.raises(ValueError, match="strictly increasing"):
        table_array([[[0, 0], [0, 1]]])


def test_axial_zero_length_is_an_error() -> None:
    x = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    rot = np.broadcast_to(np.eye(3), (2, 3, 3)).copy()
    group = make_group([[0, 1]], [AXIAL], x, stiffness=[[1.0, 0, 0, 0, 0, 0]])
    with pytest.raises(ValueError, match="axial spring 0 .* zero length"):
        spring_forces(group, np.zeros((2, 3)), rot)


def test_bushing_unloaded_at_reference_and_analytic_translation() -> None:
    rng = np.random.default_rng(11)
    group, x0 = mixed_group(rng)
    eye = np.broadcast_to(np.eye(3), (5, 3, 3)).copy()
    res = spring_forces(group, x0, eye, np.zeros((5, 6)))
    bush = group.kind == BUSHING
    assert np.abs(res.force[bush]).max() < 1e-12 and np.abs(res.energy[bush]).max() < 1e-14
    # a ground bushing on identity axes: f = K_t (x - x0), pure translation
    x0 = np.array([[1.0, 2.0, 3.0]])
    g = make_group([[GROUND, 0]], [BUSHING], x0, stiffness=[[1, 2, 3, 4, 5, 6]])
    x = x0 + [[0.1, -0.2, 0.3]]
    res = spring_forces(g, x, np.eye(3)[None])
    np.testing.assert_allclose(res.force[0, 6:9], [0.1, -0.4, 0.9])
    np.testing.assert_allclose(res.force[0, :6], 0.0)
    # and a small rotation about z: moment K_rz * angle
    res = spring_forces(g, x0, so3.exp(np.array([[0, 0, 0.01]])))
    np.testing.assert_allclose(res.force[0, 9:12], [0, 0, 0.06], atol=1e-14)


def test_bushing_objectivity() -> None:
    """A rigid motion of both nodes leaves the bushing-frame strains and forces unchanged."""
    rng = np.random.default_rng(3)
    group, x0 = mixed_group(rng)
    both = (group.kind == BUSHING) & np.all(group.nodes != GROUND, axis=1)
    x, rot, vel = moved_state(rng, x0)
    res = spring_forces(group, x, rot)
    q = so3.exp(np.array([1.1, -2.0, 0.7]))
    shift = np.array([5.0, -3.0, 2.0])
    moved = spring_forces(group, x @ q.T + shift, q @ rot)
    np.testing.assert_allclose(moved.strain[both], res.strain[both], atol=1e-12)
    np.testing.assert_allclose(moved.resultant[both], res.resultant[both], atol=1e-11)
    np.testing.assert_allclose(moved.energy[both], res.energy[both], rtol=1e-12)
    # material moments are unchanged, global forces turn with q
    f, fm = res.force[both], moved.force[both]
    np.testing.assert_allclose(fm[:, 3:6], f[:, 3:6], atol=1e-11)
    np.testing.assert_allclose(fm[:, 9:12], f[:, 9:12], atol=1e-11)
    np.testing.assert_allclose(fm[:, :3], f[:, :3] @ q.T, atol=1e-11)


def test_ground_blocks_are_zero_and_balance() -> None:
    rng = np.random.default_rng(5)
    group, x0 = mixed_group(rng)
    x, rot, vel = moved_state(rng, x0)
    res = spring_forces(group, x, rot, vel)
    for s in range(group.size):
        for end in range(2):
            if group.nodes[s, end] == GROUND:
                blk = slice(6 * end, 6 * end + 6)
                assert not res.force[s, blk].any()
                assert not res.stiffness[s, blk].any() and not res.stiffness[s, :, blk].any()
                assert not res.damping[s, blk].any()
    # two-node springs: forces balance (sum of translational forces is zero)
    two = np.all(group.nodes != GROUND, axis=1)
    np.testing.assert_allclose(res.force[two, :3] + res.force[two, 6:9], 0.0, atol=1e-12)


def test_group_validation() -> None:
    x0 = np.zeros((2, 3))
    with pytest.raises(ValueError, match="both ends are the ground"):
        make_group([[GROUND, GROUND]], [AXIAL], x0)
    with pytest.raises(ValueError, match="kinds"):
        make_group([[0, 1]], [2], x0)
    with pytest.raises(ValueError, match="stiffness"):
        SpringGroup(np.zeros((1, 2), int), np.zeros(1, int), np.zeros((1, 5)), np.zeros((1, 6)),
                    np.zeros(1), np.eye(3)[None], np.zeros((1, 3)), np.zeros((1, 3)))
