"""Steady Stokes and Navier–Stokes flow on a grid's own hexahedral mesh (scikit-fem).

Weak form, for velocity u, pressure p, test functions v, q, density ρ_f, viscosity μ:

    ∫ ρ_f (u·∇)u · v  +  ∫ μ ∇u : ∇v  −  ∫ p ∇·v  = 0        (momentum)
                                       − ∫ q ∇·u  = 0        (continuity)

(the convective term is dropped for Stokes flow).  Elements: Q2–Q1 Taylor–Hood on
hexahedra — ``ElementVector(ElementHex2())`` (triquadratic, 27 nodes) for u and
``ElementHex1()`` (trilinear) for p — an inf-sup stable pair.  The geometry is the
grid's own trilinear hexahedra: every (i, j, k) cell of every block becomes one element,
nodes shared by connected faces are merged by coordinate.

Boundary conditions from the grid's face kinds:

* ``wall``   — no slip: u = V + Ω × (x − x₀), the wall's rigid motion, at every
  velocity dof on the face (vertices, mid-edges, face centres);
* ``inlet``  — u = the given inlet profile at those dofs;
* ``outlet`` — the natural condition of the form above, μ ∂u/∂n − p n = 0 ("do
  nothing", traction-free in the pseudo-traction sense): fully developed flow leaves
  undisturbed, and the pressure level is fixed by it;
* ``connection`` — interior: the blocks' meshes are one mesh.

Where faces of different kinds share an edge, walls win over inlets (no slip at an
inlet's rim).  With no outlet the pressure is defined up to a constant: one pressure dof
is pinned to zero.

Navier–Stokes: Newton's method from the Stokes solution (``method="newton"``, the
default) or Picard (Oseen) iteration (``method="picard"``), stopped when the largest
velocity update is below ``tolerance`` times the largest velocity.  Linear systems are
solved by SciPy's sparse direct solver (SuperLU).

The solution goes back to the grid nodes: the block nodes are the mesh vertices, and the
Q2 velocity's vertex dofs are its values there.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from skfem import Basis, BilinearForm, ElementHex1, ElementHex2, ElementVector, FacetBasis, Functional, MeshHex
from skfem.helpers import ddot, div, dot, grad, mul

from .properties import Fluid

__all__ = ["GridMesh", "BoundaryPatch", "FlowSolution", "grid_hex_mesh", "poiseuille_inlets", "stokes_flow",
           "navier_stokes_flow", "solve_stokes", "solve_navier_stokes", "NONLINEAR_METHODS"]

FACE_NAMES = ("imin", "imax", "jmin", "jmax", "kmin", "kmax")
_COMPONENTS = ("u^1", "u^2", "u^3")
#: Navier–Stokes iterations, by name
NONLINEAR_METHODS = ("newton", "picard")

# corner offsets (di, dj, dk) in scikit-fem's reference ordering of a hexahedron
_HEX_CORNERS = ((0, 0, 0), (0, 0, 1), (0, 1, 0), (1, 0, 0),
                (0, 1, 1), (1, 0, 1), (1, 1, 0), (1, 1, 1))


# ---------------------------------------------------------------------------- mesh

@dataclass(frozen=True)
class BoundaryPatch:
    """The mesh facets that came from one block face, with that face's condition."""

    block: str
    face_name: str
    face: object           # grids.Face: kind, and for walls the rigid motion
    facets: np.ndarray     # facet indices into ``mesh.facets``

    @property
    def kind(self) -> str:
        return self.face.kind


@dataclass(frozen=True)
class GridMesh:
    """A multi-block grid as one scikit-fem hexahedral mesh.

    ``block_vertices[name]`` is the (ni, nj, nk) array of mesh vertex indices of that
    block's nodes; ``boundary`` the patches of non-connection faces.
    """

    mesh: MeshHex
    block_vertices: Mapping[str, np.ndarray]
    boundary: tuple[BoundaryPatch, ...]

    def facets_of_kind(self, kind: str) -> np.ndarray:
        found = [p.facets for p in self.boundary if p.kind == kind]
        return np.concatenate(found) if found else np.zeros(0, dtype=np.int64)


def _face_slice(face_name: str, shape) -> tuple:
    axis, side = FACE_NAMES.index(face_name) // 2, FACE_NAMES.index(face_name) % 2
    index = [slice(None)] * 3
    index[axis] = shape[axis] - 1 if side else 0
    return tuple(index)


def _merge_coincident(points: np.ndarray, tolerance: float) -> np.ndarray:
    """Label of each point, equal for points within ``tolerance`` (transitively)."""
    pairs = cKDTree(points).query_pairs(tolerance, output_type="ndarray")
    n = len(points)
    graph = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    # number the merged vertices in order of first appearance
    _, first, inverse = np.unique(labels, return_index=True, return_inverse=True)
    rank = np.empty(len(first), dtype=np.int64)
    rank[np.argsort(first)] = np.arange(len(first))
    return rank[inverse]


def grid_hex_mesh(grid, merge_tolerance: float = 1e-6) -> GridMesh:
    """Merge every block's (i, j, k) cells into one ``MeshHex`` and tag its boundary.

    Nodes closer than ``merge_tolerance`` × (the shortest cell edge of the grid) are one
    vertex.  Raises ValueError if a cell collapses, is left-handed, a connection face
    did not join another face, or a boundary facet belongs to no wall/inlet/outlet face.
    """
    blocks = tuple(grid.blocks)
    if not blocks:
        raise ValueError("the grid has no blocks")
    coordinates, offsets, shortest = [], [], np.inf
    for block in blocks:
        nodes = np.asarray(block.nodes, dtype=np.float64)
        if nodes.ndim != 4 or nodes.shape[3] != 3 or min(nodes.shape[:3]) < 2:
            raise ValueError(f"block {block.name!r}: nodes must be (ni, nj, nk, 3) with ni, nj, nk >= 2; "
                             f"got {nodes.shape}")
        for axis in range(3):
            edges = np.linalg.norm(np.diff(nodes, axis=axis), axis=-1)
            shortest = min(shortest, float(edges.min()))
        offsets.append(sum(len(c) for c in coordinates))
        coordinates.append(nodes.reshape(-1, 3))
    if not shortest > 0:
        raise ValueError("the grid has a cell edge of zero length")
    points = np.concatenate(coordinates)
    labels = _merge_coincident(points, merge_tolerance * shortest)
    vertices = np.zeros((labels.max() + 1, 3))
    vertices[labels] = points

    block_vertices, cells = {}, []
    for block, offset in zip(blocks, offsets, strict=True):
        shape = block.nodes.shape[:3]
        index = labels[offset:offset + int(np.prod(shape))].reshape(shape)
        index.setflags(write=False)
        block_vertices[block.name] = index
        ni, nj, nk = shape
        corners = [index[di:ni - 1 + di, dj:nj - 1 + dj, dk:nk - 1 + dk].reshape(-1)
                   for di, dj, dk in _HEX_CORNERS]
        cells.append(np.stack(corners))
    t = np.concatenate(cells, axis=1)
    _check_cells(vertices, t, blocks)
    mesh = MeshHex(np.ascontiguousarray(vertices.T), np.ascontiguousarray(t))

    boundary_facets = mesh.boundary_facets()
    facet_of = {tuple(sorted(f)): int(i)
                for i, f in zip(boundary_facets, mesh.facets[:, boundary_facets].T, strict=True)}
    patches, tagged = [], set()
    for block in blocks:
        index = block_vertices[block.name]
        for face_name in FACE_NAMES:
            face = block.faces[face_name]
            quad = index[_face_slice(face_name, index.shape)]
            a, b = quad.shape
            corners = np.stack([quad[:-1, :-1], quad[1:, :-1], quad[:-1, 1:], quad[1:, 1:]], axis=-1)
            keys = [tuple(sorted(c)) for c in corners.reshape(-1, 4)]
            if face.kind == "connection":
                if any(k in facet_of for k in keys):
                    raise ValueError(f"block {block.name!r} face {face_name!r} is a connection but its nodes "
                                     f"did not merge with another block's face")
                continue
            missing = [k for k in keys if k not in facet_of]
            if missing:
                raise ValueError(f"block {block.name!r} face {face_name!r} ({face.kind}) is not on the "
                                 f"boundary of the merged mesh ({len(missing)} of {len(keys)} facets are interior)")
            facets = np.array([facet_of[k] for k in keys], dtype=np.int64)
            tagged.update(facets.tolist())
            patches.append(BoundaryPatch(block.name, face_name, face, facets))
    untagged = len(boundary_facets) - len(tagged)
    if untagged:
        raise ValueError(f"{untagged} boundary facets of the merged mesh belong to no wall, inlet or "
                         f"outlet face (a connection face without a matching neighbour?)")
    return GridMesh(mesh=mesh, block_vertices=block_vertices, boundary=tuple(patches))


def _check_cells(vertices: np.ndarray, t: np.ndarray, blocks) -> None:
    if np.any(np.sort(t, axis=0)[1:] == np.sort(t, axis=0)[:-1]):
        raise ValueError("a cell has coincident corners after merging nodes (collapsed cell); "
                         "the FEM solvers need non-degenerate hexahedra")
    x = vertices[t]                              # (8, ncells, 3)
    # ∂x/∂(a, b, c) at the cell centre of the trilinear map, corners as in _HEX_CORNERS
    offsets = np.array(_HEX_CORNERS, dtype=float) * 2 - 1
    jac = np.einsum("va,vcx->cxa", offsets, x) / 8.0
    det = np.linalg.det(jac)
    if np.any(det <= 0):
        raise ValueError(f"{int(np.sum(det <= 0))} cells are left-handed or inverted "
                         f"(index directions (i, j, k) must form a right-handed system)")


def poiseuille_inlets(grid, mean_velocity: float) -> dict:
    """A fitted Poiseuille profile for every circular inlet opening of a grid.

    The inlet faces are grouped into openings (faces that share nodes); for each the
    centre is the area-weighted centroid, the axis the inward mean normal and the radius
    the largest node distance from the centre.  Returns (block, face) -> PoiseuilleFlow,
    ready for ``inlet_profile=``.
    """
    from .analytic import PoiseuilleFlow

    grid_mesh = _as_grid_mesh(grid)
    mesh = grid_mesh.mesh
    patches = [p for p in grid_mesh.boundary if p.kind == "inlet"]
    if not patches:
        raise ValueError("the grid has no inlet faces")
    # openings: connected components of patches through shared vertices
    vertex_sets = [set(np.unique(mesh.facets[:, p.facets]).tolist()) for p in patches]
    n = len(patches)
    links = [(a, b) for a in range(n) for b in range(a + 1, n) if vertex_sets[a] & vertex_sets[b]]
    adjacency = sp.coo_matrix((np.ones(len(links)), ([a for a, _ in links], [b for _, b in links])),
                              shape=(n, n))
    _, opening = connected_components(adjacency, directed=False)
    profiles = {}
    for label in np.unique(opening):
        members = [patches[i] for i in np.flatnonzero(opening == label)]
        facets = np.concatenate([p.facets for p in members])
        corners = mesh.p[:, mesh.facets[:, facets]]                   # (3, 4, nf)
        # each quad facet (corners 0-1-2-3 in cyclic order) as two triangles (0,1,2), (0,2,3)
        area_vectors = 0.5 * (np.cross((corners[:, 1] - corners[:, 0]).T, (corners[:, 2] - corners[:, 0]).T)
                              + np.cross((corners[:, 2] - corners[:, 0]).T, (corners[:, 3] - corners[:, 0]).T))
        areas = np.linalg.norm(area_vectors, axis=1)
        centre = (corners.mean(axis=1).T * areas[:, None]).sum(axis=0) / areas.sum()
        normal = np.einsum("fi,f->i", area_vectors, np.sign(area_vectors @ area_vectors[0]))
        normal /= np.linalg.norm(normal)
        # point the axis into the domain: towards the centre of the cell behind a facet
        cell = mesh.f2t[0, facets[0]]
        inward = mesh.p[:, mesh.t[:, cell]].mean(axis=1) - corners[:, :, 0].mean(axis=1)
        if inward @ normal < 0:
            normal = -normal
        radius = float(np.max(np.linalg.norm(corners.reshape(3, -1).T - centre, axis=1)))
        flow = PoiseuilleFlow(radius=radius, mean_velocity=float(mean_velocity), axis=normal, origin=centre)
        for p in members:
            profiles[(p.block, p.face_name)] = flow
    return profiles


# ----------------------------------------------------------------------------- forms

@BilinearForm
def viscous_form(u, v, w):
    """μ ∇u : ∇v"""
    return w.viscosity * ddot(grad(u), grad(v))


@BilinearForm
def divergence_form(u, q, w):
    """−q ∇·u (its transpose is −p ∇·v)"""
    return -div(u) * q


@BilinearForm
def convection_form(u, v, w):
    """ρ_f (w·∇)u · v: transport of u by the frozen velocity w"""
    return w.density * dot(mul(grad(u), w.wind), v)


@BilinearForm
def convection_newton_form(u, v, w):
    """ρ_f (u·∇)w · v: the other half of the linearised (u·∇)u"""
    return w.density * dot(mul(grad(w.wind), u), v)


@Functional
def _normal_flux(w):
    return dot(w.u, w.n)


@Functional
def _squared_error(w):
    e = w.u - w.exact
    return dot(e, e)


@Functional
def _squared_norm(w):
    return dot(w.exact, w.exact)


# ------------------------------------------------------------------------- solution

@dataclass
class FlowSolution:
    """A finite-element flow: dof vectors, bases, and the iteration history."""

    grid_mesh: GridMesh
    fluid: Fluid
    velocity_basis: Basis
    pressure_basis: Basis
    velocity_dofs: np.ndarray
    pressure_dofs: np.ndarray
    iterations: int = 0
    update_history: list = field(default_factory=list)

    def velocity_at_vertices(self) -> np.ndarray:
        """u at the mesh vertices, (n_vertices, 3): the Q2 vertex dofs."""
        return self.velocity_dofs[self.velocity_basis.nodal_dofs].T.copy()

    def pressure_at_vertices(self) -> np.ndarray:
        return self.pressure_dofs[self.pressure_basis.nodal_dofs[0]].copy()

    def on_blocks(self) -> dict[str, np.ndarray]:
        """block name -> (ni, nj, nk, 3) velocity at the block's nodes."""
        at_vertices = self.velocity_at_vertices()
        return {name: np.ascontiguousarray(at_vertices[index])
                for name, index in self.grid_mesh.block_vertices.items()}

    def pressure_on_blocks(self) -> dict[str, np.ndarray]:
        at_vertices = self.pressure_at_vertices()
        return {name: np.ascontiguousarray(at_vertices[index])
                for name, index in self.grid_mesh.block_vertices.items()}

    def boundary_flux(self, kind: str) -> float:
        """∫ u·n dA over the faces of ``kind`` ("wall", "inlet", "outlet"), n outward [m³/s].

        With Q1 pressure the constant is a test function of continuity, so the fluxes of
        all kinds sum to zero up to the linear solver's round-off.
        """
        facets = self.grid_mesh.facets_of_kind(kind)
        if len(facets) == 0:
            return 0.0
        basis = FacetBasis(self.grid_mesh.mesh, self.velocity_basis.elem, facets=facets,
                           intorder=4)
        return float(_normal_flux.assemble(basis, u=basis.interpolate(self.velocity_dofs)))

    def relative_l2_error(self, exact: Callable[[np.ndarray], np.ndarray]) -> float:
        """‖u_h − u‖ / ‖u‖ in L2 over the mesh, for an exact velocity ``exact(x (N,3))``."""
        basis = self.velocity_basis
        x = basis.mapping.F(basis.X)                      # (3, ncells, nqp)
        shape = x.shape
        values = np.asarray(exact(x.reshape(3, -1).T)).T.reshape(shape)
        uh = basis.interpolate(self.velocity_dofs)
        error = _squared_error.assemble(basis, u=uh, exact=values)
        norm = _squared_norm.assemble(basis, exact=values)
        return float(np.sqrt(error / norm))


# --------------------------------------------------------------------------- solver

def _profile_function(profile):
    if profile is None:
        return None
    if hasattr(profile, "velocity"):
        return profile.velocity
    if callable(profile):
        return profile
    raise ValueError(f"inlet_profile = {profile!r} is invalid; allowed: a callable x (N,3) -> (N,3), "
                     f"a flow object with .velocity, or a mapping (block, face) -> one of those")


def _inlet_for(patch: BoundaryPatch, inlet_profile):
    if isinstance(inlet_profile, Mapping):
        key = (patch.block, patch.face_name)
        if key not in inlet_profile:
            raise ValueError(f"no inlet profile for inlet face {key}; given: {sorted(inlet_profile)}")
        return _profile_function(inlet_profile[key])
    function = _profile_function(inlet_profile)
    if function is None:
        raise ValueError(f"block {patch.block!r} face {patch.face_name!r} is an inlet: give inlet_profile")
    return function


def _dirichlet(grid_mesh: GridMesh, basis: Basis, inlet_profile):
    """Dirichlet dof indices and values of the velocity (walls override inlets)."""
    values = np.zeros(basis.N)
    constrained = np.zeros(basis.N, dtype=bool)
    locations = basis.doflocs
    ordered = [p for p in grid_mesh.boundary if p.kind == "inlet"] + \
              [p for p in grid_mesh.boundary if p.kind == "wall"]
    for patch in ordered:
        dofs = basis.get_dofs(facets=patch.facets)
        if patch.kind == "wall":
            function = patch.face.wall_velocity if hasattr(patch.face, "wall_velocity") else \
                (lambda x, f=patch.face: np.asarray(f.velocity) + np.cross(
                    np.asarray(f.angular_velocity), x - np.asarray(f.origin)))
        else:
            function = _inlet_for(patch, inlet_profile)
        for component, name in enumerate(_COMPONENTS):
            index = dofs.all(name)
            velocity = np.asarray(function(np.ascontiguousarray(locations[:, index].T)), dtype=float)
            if velocity.shape != (len(index), 3):
                raise ValueError(f"boundary velocity for {patch.block!r}/{patch.face_name!r} returned shape "
                                 f"{velocity.shape}; expected ({len(index)}, 3)")
            values[index] = velocity[:, component]
            constrained[index] = True
    return np.flatnonzero(constrained), values


def _sparse_solve(matrix, rhs):
    """Direct solve of the saddle-point system.

    SuperLU with a minimum-degree ordering of AᵀA + A in symmetric mode and a small
    pivot threshold: on these systems it is 5–10 times faster, with a quarter of the
    fill, than SciPy's default COLAMD ordering (measured: 1.0 s vs 5.9 s, 9009 dofs).
    Falls back to the default if the residual is not small.
    """
    rhs_norm = max(np.linalg.norm(rhs), 1e-300)
    try:
        factor = spla.splu(matrix, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.01,
                           options=dict(SymmetricMode=True))
        x = factor.solve(rhs)
        if np.all(np.isfinite(x)) and np.linalg.norm(matrix @ x - rhs) <= 1e-9 * rhs_norm:
            return x
    except RuntimeError:                      # singular pivot in symmetric mode
        pass
    return spla.splu(matrix).solve(rhs)


class _TaylorHoodAssembler:
    """Vectorised assembly of the Q2–Q1 matrices, equal to ``asm`` of the forms above.

    scikit-fem's ``asm`` calls a form once per pair of local basis functions (81² for
    the vector Q2 hexahedron), which makes each Navier–Stokes iteration take seconds.
    Here each matrix is one ``einsum`` per chunk of cells over the scalar Q2 basis; the
    vector dofs are interleaved (dof 3s + a is component a of scalar dof s), which the
    constructor checks.  ``tests/test_fluid_fem.py`` compares every matrix with ``asm``.
    """

    CHUNK = 256   # cells per einsum: bounds the (cells, 81, 81) local arrays

    def __init__(self, velocity_basis: Basis, pressure_basis: Basis):
        mesh = velocity_basis.mesh
        scalar = Basis(mesh, ElementHex2(), quadrature=velocity_basis.quadrature)
        interleaved = np.stack([3 * scalar.element_dofs + a for a in range(3)], axis=1)
        if not np.array_equal(interleaved.reshape(-1, mesh.nelements), velocity_basis.element_dofs):
            raise RuntimeError("unexpected dof layout of ElementVector(ElementHex2()) in this scikit-fem")
        self.dofs = scalar.element_dofs                                  # (27, cells)
        self.pressure_dofs = pressure_basis.element_dofs                 # (8, cells)
        self.phi = np.array([np.asarray(f[0]) for f in scalar.basis])          # (27, cells, qp)
        self.dphi = np.array([f[0].grad for f in scalar.basis])          # (27, 3, cells, qp)
        self.psi = np.array([np.asarray(f[0]) for f in pressure_basis.basis])  # (8, cells, qp)
        self.dx = scalar.dx                                              # (cells, qp)
        self.n_velocity = velocity_basis.N
        self.n_pressure = pressure_basis.N

    def _chunks(self):
        n = self.dx.shape[0]
        for start in range(0, n, self.CHUNK):
            yield slice(start, min(start + self.CHUNK, n))

    def _sum(self, blocks, shape):
        """Sum of COO blocks (rows, cols, values) as one CSR matrix."""
        total = sp.csr_matrix(shape)
        for rows, cols, values in blocks:
            total = total + sp.coo_matrix((values.ravel(), (rows.ravel(), cols.ravel())),
                                          shape=shape).tocsr()
        return total

    def _vector_indices(self, cells):
        """Global row/col indices of the (cells, 27, 3, 27, 3) local vector matrices."""
        d = self.dofs[:, cells].T                                        # (c, 27)
        v = 3 * d[:, :, None] + np.arange(3)                             # (c, 27, 3)
        rows = np.broadcast_to(v[:, :, :, None, None], v.shape + (27, 3))
        cols = np.broadcast_to(v[:, None, None, :, :], v.shape[:1] + (27, 3) + v.shape[1:])
        return rows, cols

    def viscous(self, viscosity: float):
        """∫ μ ∇u : ∇v — the scalar Laplacian on each velocity component."""
        eye = np.eye(3)

        def blocks():
            for c in self._chunks():
                local = viscosity * np.einsum("ikeq,jkeq,eq->eij", self.dphi[:, :, c], self.dphi[:, :, c],
                                              self.dx[c])
                rows, cols = self._vector_indices(c)
                yield rows, cols, np.einsum("eij,ab->eiajb", local, eye)
        return self._sum(blocks(), (self.n_velocity,) * 2)

    def divergence(self):
        """∫ −q ∇·u, shape (pressure dofs, velocity dofs)."""
        def blocks():
            for c in self._chunks():
                local = -np.einsum("meq,jbeq,eq->emjb", self.psi[:, c], self.dphi[:, :, c], self.dx[c])
                d = self.dofs[:, c].T
                cols = 3 * d[:, :, None] + np.arange(3)                  # (c, 27, 3)
                rows = self.pressure_dofs[:, c].T                        # (c, 8)
                yield (np.broadcast_to(rows[:, :, None, None], local.shape),
                       np.broadcast_to(cols[:, None, :, :], local.shape), local)
        return self._sum(blocks(), (self.n_pressure, self.n_velocity))

    def convection(self, wind: np.ndarray, density: float, newton: bool):
        """∫ ρ (w·∇)u · v, plus ∫ ρ (u·∇)w · v if ``newton``; w the velocity dof vector."""
        w_nodal = wind.reshape(-1, 3)
        eye = np.eye(3)

        def blocks():
            for c in self._chunks():
                w_local = w_nodal[self.dofs[:, c]]                       # (27, c, 3)
                phi, dphi, dx = self.phi[:, c], self.dphi[:, :, c], self.dx[c]
                w = np.einsum("iea,ieq->aeq", w_local, phi)              # w at the quadrature points
                transport = np.einsum("aeq,jaeq->jeq", w, dphi)          # w·∇φ_j
                local = density * np.einsum("ieq,jeq,eq->eij", phi, transport, dx)
                vector = np.einsum("eij,ab->eiajb", local, eye)
                if newton:
                    grad_w = np.einsum("iea,ibeq->abeq", w_local, dphi)  # ∂w_a/∂x_b
                    vector = vector + density * np.einsum("ieq,jeq,abeq,eq->eiajb", phi, phi, grad_w, dx)
                rows, cols = self._vector_indices(c)
                yield rows, cols, vector
        return self._sum(blocks(), (self.n_velocity,) * 2)


class _SaddlePointProblem:
    """The assembled Stokes blocks, Dirichlet data, and a solver for a given convection."""

    def __init__(self, grid_mesh: GridMesh, fluid: Fluid, inlet_profile, intorder: int):
        if not isinstance(fluid, Fluid):
            raise ValueError(f"fluid = {fluid!r} is invalid; allowed: a fluid.Fluid")
        self.grid_mesh, self.fluid = grid_mesh, fluid
        mesh = grid_mesh.mesh
        self.ubasis = Basis(mesh, ElementVector(ElementHex2()), intorder=intorder)
        self.pbasis = Basis(mesh, ElementHex1(), quadrature=self.ubasis.quadrature)
        self.assembler = _TaylorHoodAssembler(self.ubasis, self.pbasis)
        self.viscous = self.assembler.viscous(fluid.viscosity)
        self.divergence = self.assembler.divergence()                     # (Np, Nu)
        nu, npr = self.ubasis.N, self.pbasis.N
        self.nu, self.npr = nu, npr
        u_dofs, u_values = _dirichlet(grid_mesh, self.ubasis, inlet_profile)
        d_dofs = [u_dofs]
        self.values = np.concatenate([u_values, np.zeros(npr)])
        if len(grid_mesh.facets_of_kind("outlet")) == 0:
            d_dofs.append(np.array([nu], dtype=np.int64))   # pin one pressure dof
        self.dirichlet = np.concatenate(d_dofs)
        free = np.ones(nu + npr, dtype=bool)
        free[self.dirichlet] = False
        self.free = np.flatnonzero(free)

    def matrix(self, wind=None, newton=False):
        momentum = self.viscous
        if wind is not None:
            momentum = momentum + self.assembler.convection(wind, self.fluid.density, newton)
        return sp.bmat([[momentum, self.divergence.T], [self.divergence, None]], format="csr")

    def solve(self, matrix, rhs, dirichlet_values):
        """Solve matrix x = rhs with x = dirichlet_values on the Dirichlet dofs."""
        x = dirichlet_values.copy()
        x[self.free] = 0.0
        reduced_rhs = (rhs - matrix @ x)[self.free]
        reduced = matrix[self.free][:, self.free].tocsc()
        x[self.free] = _sparse_solve(reduced, reduced_rhs)
        return x

    def residual(self, x):
        """Navier–Stokes residual of x = (u, p)."""
        return self.matrix(wind=x[:self.nu]) @ x

    def solution(self, x, iterations=0, history=None) -> FlowSolution:
        return FlowSolution(self.grid_mesh, self.fluid, self.ubasis, self.pbasis,
                            x[:self.nu].copy(), x[self.nu:].copy(), iterations, list(history or []))


def _as_grid_mesh(grid) -> GridMesh:
    return grid if isinstance(grid, GridMesh) else grid_hex_mesh(grid)


def stokes_flow(grid, fluid: Fluid, inlet_profile=None, *, intorder: int = 4) -> FlowSolution:
    """Steady Stokes flow on ``grid`` (a MultiBlockGrid or a prepared :class:`GridMesh`)."""
    problem = _SaddlePointProblem(_as_grid_mesh(grid), fluid, inlet_profile, intorder)
    x = problem.solve(problem.matrix(), np.zeros(problem.nu + problem.npr), problem.values)
    return problem.solution(x)


def navier_stokes_flow(grid, fluid: Fluid, inlet_profile=None, *, method: str = "newton",
                       tolerance: float = 1e-8, max_iterations: int = 30,
                       intorder: int = 4) -> FlowSolution:
    """Steady Navier–Stokes flow, by Newton or Picard iteration from the Stokes flow.

    Converged when max|δu| ≤ ``tolerance`` · max|u|; raises RuntimeError (with the
    update history) after ``max_iterations``.
    """
    if method not in NONLINEAR_METHODS:
        raise ValueError(f"unknown nonlinear method {method!r}; valid: "
                         + ", ".join(repr(m) for m in NONLINEAR_METHODS))
    if not (isinstance(tolerance, float) and 0 < tolerance < 1):
        raise ValueError(f"tolerance = {tolerance!r} is invalid; allowed: 0 < tolerance < 1")
    problem = _SaddlePointProblem(_as_grid_mesh(grid), fluid, inlet_profile, intorder)
    zeros = np.zeros(problem.nu + problem.npr)
    x = problem.solve(problem.matrix(), zeros, problem.values)
    homogeneous = np.zeros_like(zeros)
    history = []
    for iteration in range(1, max_iterations + 1):
        u = x[:problem.nu]
        if method == "newton":
            jacobian = problem.matrix(wind=u, newton=True)
            step = problem.solve(jacobian, -problem.residual(x), homogeneous)
            new = x + step
        else:
            new = problem.solve(problem.matrix(wind=u), zeros, problem.values)
        update = np.max(np.abs(new[:problem.nu] - u)) / max(np.max(np.abs(new[:problem.nu])), 1e-300)
        history.append(float(update))
        x = new
        if update <= tolerance:
            return problem.solution(x, iteration, history)
    raise RuntimeError(f"Navier–Stokes ({method}) did not converge in {max_iterations} iterations; "
                       f"relative velocity updates: {', '.join(f'{h:.2e}' for h in history)}")


def solve_stokes(grid, fluid: Fluid, inlet_profile=None, **options) -> dict[str, np.ndarray]:
    """Stokes velocity at every block's nodes: block name -> (ni, nj, nk, 3)."""
    return stokes_flow(grid, fluid, inlet_profile, **options).on_blocks()


def solve_navier_stokes(grid, fluid: Fluid, inlet_profile=None, **options) -> dict[str, np.ndarray]:
    """Navier–Stokes velocity at every block's nodes: block name -> (ni, nj, nk, 3)."""
    return navier_stokes_flow(grid, fluid, inlet_profile, **options).on_blocks()
