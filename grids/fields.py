"""Fluid fields at grid nodes, in physical and in mapped space.

- u_f   physical fluid velocity at the nodes (from ``fluid/`` or a callable)
- U     contravariant velocity, U = C·u_f  (U_i = ∂ξ_i/∂x_j u_j)
- ω     vorticity ω = ∇×u_f, by the chain rule ∂u_a/∂x_b = Σ_l (∂u_a/∂ξ_l) C_lb from
        second-order mapped-space differences of u_f (same stencils as the metrics)
- Γ     mapped vorticity, Γ = C·ω

With these differences a field linear in x has its gradient reproduced to round-off
(the differences of u_f and of x are the same linear combination), so the vorticity of
solid-body rotation is exactly 2Ω at every node.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .block import Block
from .multiblock import MultiBlockGrid


def _check_node_vectors(block: Block, values, what: str) -> np.ndarray:
    arr = np.asarray(values, dtype=np.float64)
    if arr.shape != block.nodes.shape:
        raise ValueError(f"block {block.name!r}: {what} must have shape {block.nodes.shape}; got {arr.shape}")
    return arr


def contravariant_velocity(block: Block, fluid_velocity) -> np.ndarray:
    """U = C·u_f at the nodes, (ni, nj, nk, 3)."""
    u = _check_node_vectors(block, fluid_velocity, "fluid velocity")
    return np.einsum("...ij,...j->...i", block.basis_matrix, u)


def velocity_gradient(block: Block, fluid_velocity) -> np.ndarray:
    """∂u_a/∂x_b at the nodes, (ni, nj, nk, 3, 3), by the chain rule from
    second-order mapped-space differences."""
    u = _check_node_vectors(block, fluid_velocity, "fluid velocity")
    du_dxi = np.stack([np.gradient(u, axis=ax, edge_order=2) for ax in range(3)], axis=-1)  # [..., a, l]
    return np.einsum("...al,...lb->...ab", du_dxi, block.basis_matrix)


def vorticity(block: Block, fluid_velocity) -> np.ndarray:
    """ω = ∇×u_f at the nodes, (ni, nj, nk, 3)."""
    g = velocity_gradient(block, fluid_velocity)
    return np.stack([g[..., 2, 1] - g[..., 1, 2], g[..., 0, 2] - g[..., 2, 0], g[..., 1, 0] - g[..., 0, 1]], axis=-1)


_node_vorticity = vorticity  # the name `vorticity` is shadowed by arguments below


def mapped_vorticity(block: Block, vorticity_nodes) -> np.ndarray:
    """Γ = C·ω at the nodes, (ni, nj, nk, 3)."""
    w = _check_node_vectors(block, vorticity_nodes, "vorticity")
    return np.einsum("...ij,...j->...i", block.basis_matrix, w)


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=np.float64)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class NodeFields:
    """Per block node fields for the particle sampler, all read-only.

    velocity[b]               u_f (ni, nj, nk, 3)
    vorticity[b]              ω   (ni, nj, nk, 3)
    contravariant_velocity[b] U = C·u_f
    mapped_vorticity[b]       Γ = C·ω
    basis_matrix[b]           C (the block's own metric, shared)
    """

    grid: MultiBlockGrid
    velocity: tuple[np.ndarray, ...]
    vorticity: tuple[np.ndarray, ...]

    def __post_init__(self):
        if len(self.velocity) != len(self.grid.blocks) or len(self.vorticity) != len(self.grid.blocks):
            raise ValueError("one velocity and one vorticity array per block are needed")
        blocks = self.grid.blocks
        vel = tuple(_readonly(_check_node_vectors(b, u, "fluid velocity"))
                    for b, u in zip(blocks, self.velocity, strict=True))
        vor = tuple(_readonly(_check_node_vectors(b, w, "vorticity"))
                    for b, w in zip(blocks, self.vorticity, strict=True))
        object.__setattr__(self, "velocity", vel)
        object.__setattr__(self, "vorticity", vor)

    @classmethod
    def from_arrays(cls, grid: MultiBlockGrid, velocity: Sequence[np.ndarray],
                    vorticity: Sequence[np.ndarray] | None = None) -> NodeFields:
        """From node velocities per block; the vorticity is differenced from them unless given."""
        velocity = list(velocity)
        if vorticity is None:
            # not strict: a count of arrays that is not one per block gets the constructor's message
            vorticity = [_node_vorticity(b, u) for b, u in zip(grid.blocks, velocity, strict=False)]
        return cls(grid, tuple(velocity), tuple(vorticity))

    @classmethod
    def from_function(cls, grid: MultiBlockGrid, fluid_velocity: Callable[[np.ndarray], np.ndarray],
                      vorticity: Callable[[np.ndarray], np.ndarray] | None = None) -> NodeFields:
        """From a callable u_f(x) -> (N, 3) evaluated at the nodes. The vorticity is
        differenced from the node velocities unless an analytic ω(x) is given."""
        vel = [np.asarray(fluid_velocity(b.nodes.reshape(-1, 3)), float).reshape(b.nodes.shape) for b in grid.blocks]
        vor = None
        if vorticity is not None:
            vor = [np.asarray(vorticity(b.nodes.reshape(-1, 3)), float).reshape(b.nodes.shape) for b in grid.blocks]
        return cls.from_arrays(grid, vel, vor)

    @cached_property
    def contravariant_velocity(self) -> tuple[np.ndarray, ...]:
        return tuple(_readonly(contravariant_velocity(b, u))
                     for b, u in zip(self.grid.blocks, self.velocity, strict=True))

    @cached_property
    def mapped_vorticity(self) -> tuple[np.ndarray, ...]:
        return tuple(_readonly(mapped_vorticity(b, w)) for b, w in zip(self.grid.blocks, self.vorticity, strict=True))

    @property
    def basis_matrix(self) -> tuple[np.ndarray, ...]:
        return tuple(b.basis_matrix for b in self.grid.blocks)
