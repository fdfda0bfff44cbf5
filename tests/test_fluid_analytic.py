"""Analytic flows (fluid/analytic.py): vorticity is the curl, flows are divergence-free,
boundary values and flow rates are those of the named flow."""
import numpy as np
import pytest

import grids.builders as gb
from fluid.analytic import (
    CouetteFlow,
    LinearShearFlow,
    PoiseuilleFlow,
    SolidBodyRotation,
    UniformFlow,
    velocity_at_nodes,
    vorticity_at_nodes,
)


def velocity_gradient(flow, x, h=1e-6):
    """∂u_a/∂x_b by central differences, (N, 3, 3)."""
    grad = np.empty((len(x), 3, 3))
    for b in range(3):
        step = np.zeros(3)
        step[b] = h
        grad[:, :, b] = (flow.velocity(x + step) - flow.velocity(x - step)) / (2 * h)
    return grad


def curl(grad):
    return np.stack([grad[:, 2, 1] - grad[:, 1, 2], grad[:, 0, 2] - grad[:, 2, 0],
                     grad[:, 1, 0] - grad[:, 0, 1]], axis=1)


FLOWS = [
    UniformFlow((0.3, -1.0, 2.0)),
    SolidBodyRotation((0.5, -2.0, 1.0), origin=(0.1, 0.2, -0.3)),
    CouetteFlow(0.2, 1.0, 3.0, -1.0, axis=(1.0, 1.0, 0.0), origin=(0.0, 0.1, 0.0)),
    PoiseuilleFlow(1.0, 0.7, axis=(0.0, 1.0, 1.0), origin=(0.2, 0.0, 0.0)),
    LinearShearFlow(4.0, flow_direction=(0.0, 0.0, 1.0), gradient_direction=(1.0, 1.0, 0.0)),
]


def points_in(flow, n=40, seed=0):
    """Random points inside each flow's domain of definition."""
    rng = np.random.default_rng(seed)
    if isinstance(flow, (CouetteFlow, PoiseuilleFlow)):
        axis = flow.axis
        e1 = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(axis, e1)
        lo = getattr(flow, "inner_radius", 0.0)
        hi = getattr(flow, "outer_radius", getattr(flow, "radius", 1.0))
        r = rng.uniform(lo + 0.05, hi - 0.05, n)
        theta = rng.uniform(0, 2 * np.pi, n)
        s = rng.uniform(-1, 1, n)
        return flow.origin + r[:, None] * (np.cos(theta)[:, None] * e1 + np.sin(theta)[:, None] * e2) \
            + s[:, None] * axis
    return rng.uniform(-1, 1, (n, 3))


@pytest.mark.parametrize("flow", FLOWS, ids=lambda f: type(f).__name__)
def test_vorticity_is_the_curl_and_flow_is_divergence_free(flow):
    x = points_in(flow)
    grad = velocity_gradient(flow, x)
    scale = max(1.0, np.abs(flow.velocity(x)).max())
    np.testing.assert_allclose(flow.vorticity(x), curl(grad), atol=1e-7 * scale)
    np.testing.assert_allclose(np.trace(grad, axis1=1, axis2=2), 0.0, atol=1e-7 * scale)
    assert flow.velocity(x.reshape(4, 10, 3)).shape == (4, 10, 3)


def test_couette_meets_both_cylinders():
    flow = CouetteFlow(0.3, 0.8, 2.0, -0.5)
    for radius, omega in ((0.3, 2.0), (0.8, -0.5)):
        theta = np.linspace(0, 2 * np.pi, 7)
        x = np.stack([radius * np.cos(theta), radius * np.sin(theta), np.linspace(-1, 1, 7)], axis=1)
        expected = np.cross([0.0, 0.0, omega], x)
        np.testing.assert_allclose(flow.velocity(x), expected, atol=1e-14)
    with pytest.raises(ValueError, match=r"defined for 0.3 <= r <= 0.8"):
        flow.velocity([[0.1, 0.0, 0.0]])


def test_poiseuille_mean_velocity_and_wall_value():
    flow = PoiseuilleFlow(radius=0.02, mean_velocity=0.3, axis=(1.0, 0.0, 0.0))
    # flow rate by the midpoint rule in r: Q = ∫ u 2π r dr
    r = (np.arange(20000) + 0.5) * 0.02 / 20000
    x = np.stack([np.zeros_like(r), r, np.zeros_like(r)], axis=1)
    rate = np.sum(flow.velocity(x)[:, 0] * 2 * np.pi * r) * (0.02 / 20000)
    assert rate / (np.pi * 0.02**2) == pytest.approx(0.3, rel=1e-7)
    assert np.all(flow.velocity([[5.0, 0.0, 0.02]]) == 0)
    with pytest.raises(ValueError, match="r <= 0.02"):
        flow.velocity([[0.0, 0.03, 0.0]])


def test_construction_errors_name_the_field():
    with pytest.raises(ValueError, match="outer_radius"):
        CouetteFlow(1.0, 0.5, 1.0, 1.0)
    with pytest.raises(ValueError, match="gradient_direction .* perpendicular"):
        LinearShearFlow(1.0, flow_direction=(1, 0, 0), gradient_direction=(1, 1, 0))
    with pytest.raises(ValueError, match="axis .* non-zero"):
        PoiseuilleFlow(1.0, 1.0, axis=(0, 0, 0))
    with pytest.raises(ValueError, match="radius"):
        PoiseuilleFlow(-1.0, 1.0)


def test_flows_on_a_grid_give_node_arrays_per_block():
    grid = gb.drum(cells_around=8, cells_radial=2, cells_axial=4, axial_blocks=2)
    flow = SolidBodyRotation((gb.DRUM_ANGULAR_VELOCITY, 0.0, 0.0))
    velocity = velocity_at_nodes(flow, grid)
    vorticity = vorticity_at_nodes(flow, grid)
    assert set(velocity) == {b.name for b in grid.blocks}
    for block in grid.blocks:
        assert velocity[block.name].shape == block.nodes.shape
        assert velocity[block.name].flags.c_contiguous
        np.testing.assert_allclose(vorticity[block.name][..., 0], 2 * gb.DRUM_ANGULAR_VELOCITY)
