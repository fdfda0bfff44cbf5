"""The coupling's fused update (one compiled pass: locate, interpolate, laws, add)
against the composition it replaces, ``ParticleSampler.sample`` then
``FluidForceModel.add_to``: the same forces and torques to the bit, inside and outside
the grid, across moves, walks, renumbering and new particles."""
import math

import numpy as np
import pytest

import fluid
import grids
from coupling.fluid_coupling import FluidCoupling
from coupling.guards import RunStopped
from grids import LocationCache, ParticleSampler
from particles.dem import DEM
from particles.fluid_forces import FluidForceModel
from particles.species import Species
from particles.state import ParticleState

SPECIES = [Species("bead", 2e-5, 1140.0, 0.5, 0.3, 1e3)]      # small: no two touch
LAWS = [("schiller-naumann", "oesterle-bui-dinh", "dennis-singh-ingham", True),
        ("stokes", "rubinow-keller", "stokes", False),
        ("schiller-naumann", "none", "none", True)]


def drum_grid():
    return grids.drum(cells_around=16, cells_radial=2, cells_axial=8, axial_blocks=2)


def scattered_dem(grid, n, rng):
    """n beads at random through the grid's bounding box and a little beyond (a
    third or so outside the drum), moving and spinning at random, no contacts."""
    lo, hi = grid.bounds
    pad = 0.05 * (hi - lo)
    x = rng.uniform(lo - pad, hi + pad, size=(n, 3))
    st = ParticleState.from_species(SPECIES, [0], x, velocity=rng.normal(0, 0.5, (n, 3)),
                                    angular_velocity=rng.normal(0, 50.0, (n, 3)), ids=np.arange(n) * 3 + 7)
    dem = DEM(SPECIES, st, dt=1e-8, gravity=(0.3, -9.81, 1.2))
    return dem


def composed(coupling, sampler, dem, cache):
    """The forces as a sampler and the laws' kernel give them, one pass each."""
    st, n = dem.state, dem.n_owned
    u, w, inside = sampler.sample(st.position[:n], cache, coupling.method)
    u = np.where(inside[:, None], u, 0.0)
    w = np.where(inside[:, None], w, 0.0)
    force, torque = np.zeros((n, 3)), np.zeros((n, 3))
    coupling.model.add_to(u, w, st.velocity[:n], st.angular_velocity[:n], st.radius[:n], st.mass[:n],
                          dem.gravity, force, torque)
    force[~inside] = 0.0
    torque[~inside] = 0.0
    return force, torque, inside


def fused(coupling, dem):
    dem.external_force[:] = 0.0
    dem.external_torque[:] = 0.0
    coupling(dem)
    return dem.external_force[: dem.n_owned].copy(), dem.external_torque[: dem.n_owned].copy()


@pytest.mark.parametrize("method", ["mapped", "physical"])
@pytest.mark.parametrize("laws", LAWS, ids=lambda laws: laws[1])
def test_the_fused_update_gives_the_sampler_and_laws_forces_bit_for_bit(method, laws):
    rng = np.random.default_rng(21)
    grid = drum_grid()
    flow = fluid.SolidBodyRotation((5.0, 1.0, -2.0))
    drag, lift, torque, buoyancy = laws
    model = FluidForceModel(fluid.WATER, drag=drag, lift=lift, torque=torque, buoyancy=buoyancy)
    dem = scattered_dem(grid, 3000, rng)
    coupling = FluidCoupling(grid, flow, model, interval=1, method=method).attach(dem)
    sampler, reference = ParticleSampler(grid, coupling.fields), LocationCache.cold(dem.n_owned)
    insides, found_again = [], []
    confirm = coupling.sampler.confirm

    def counted_confirm(*args):
        status, u, w = confirm(*args)
        found_again.append(int(np.count_nonzero(status == 0)))
        return status, u, w

    coupling.sampler.confirm = counted_confirm
    for call in range(6):
        st = dem.state
        if call == 3:       # the engine renumbers its particles: the guesses follow by id
            order = rng.permutation(st.n)
            st.reorder(order)
            reference = reference.take(order)
        if call == 5:       # some leave, others arrive: those start cold
            keep = np.sort(rng.choice(st.n, st.n - 200, replace=False))
            arrivals = scattered_dem(grid, 300, rng).state
            arrivals.ids = arrivals.ids + 100000
            dem.state = ParticleState.concatenate([st.take(keep), arrivals])
            dem.n_owned = dem.state.n
            dem.enable_external_forces()
            reference = reference.take(keep).concatenate(LocationCache.cold(300))
        if call == 4:       # guesses far from the particles: walks that end on a wall, then the
            # retry from the nearest nodes finds them
            rows = rng.choice(dem.n_owned, 300, replace=False)
            for c in (coupling._cache, reference):
                c.block[rows] = 0
                c.cell[rows] = 0
        # a move of up to a cell or so, so that some particles walk and a few cross blocks
        dem.state.position += rng.normal(0, 1.5e-3, dem.state.position.shape)
        want_force, want_torque, inside = composed(coupling, sampler, dem, reference)
        got_force, got_torque = fused(coupling, dem)
        assert np.array_equal(got_force, want_force) and np.array_equal(got_torque, want_torque)
        insides.append(inside.mean())
    # the case has particles on either side of the drum's wall, and forces on those inside
    assert 0.3 < min(insides) and max(insides) < 0.9
    assert max(found_again) > 0
    assert np.all(np.any(got_force[inside] != 0, axis=1))
    assert not np.any(got_force[~inside]) and not np.any(got_torque[~inside])


def test_the_fused_update_adds_to_what_is_held():
    rng = np.random.default_rng(4)
    grid = drum_grid()
    model = FluidForceModel(fluid.AIR)
    dem = scattered_dem(grid, 500, rng)
    coupling = FluidCoupling(grid, fluid.SolidBodyRotation((5.0, 0, 0)), model, interval=1).attach(dem)
    alone = fused(coupling, dem)
    held = rng.normal(size=(2, dem.state.n, 3))
    dem.external_force[:], dem.external_torque[:] = held
    coupling(dem)
    assert np.array_equal(dem.external_force, held[0] + alone[0])
    assert np.array_equal(dem.external_torque, held[1] + alone[1])


def test_a_particle_off_the_grid_stops_the_update_and_leaves_the_held_forces_as_they_were():
    rng = np.random.default_rng(5)
    grid = drum_grid()
    dem = scattered_dem(grid, 400, rng)
    dem.state.position[:] *= 0.3                 # all well inside the drum
    coupling = FluidCoupling(grid, fluid.SolidBodyRotation((5.0, 0, 0)), FluidForceModel(fluid.AIR),
                             interval=1, outside="error").attach(dem)
    dem.state.position[17] = (0.0, 0.0, 1.0)     # far beyond the wall
    held = dem.external_force.copy(), dem.external_torque.copy()
    with pytest.raises(RunStopped, match=rf"particle id {dem.state.ids[17]} at \[0.0, 0.0, 1.0\] has left the grid"):
        coupling(dem)
    assert np.array_equal(dem.external_force, held[0]) and np.array_equal(dem.external_torque, held[1])


def test_the_common_update_allocates_no_particle_arrays():
    """The same particles in the same rows: the location cache and the buffers are
    kept, the fused kernel writes into the engine's arrays."""
    rng = np.random.default_rng(6)
    grid = drum_grid()
    dem = scattered_dem(grid, 300, rng)
    dem.state.position[:] *= 0.3
    coupling = FluidCoupling(grid, fluid.SolidBodyRotation((5.0, 0, 0)), FluidForceModel(fluid.AIR),
                             interval=1).attach(dem)
    cache, missed, force = coupling._cache, coupling._missed, dem.external_force
    for _ in range(3):
        dem.state.position += 1e-5
        fused(coupling, dem)
    assert coupling._cache is cache and coupling._missed is missed and dem.external_force is force
    assert coupling.evaluations == 4 and math.isfinite(float(np.abs(force).sum()))
