"""Two glass spheres of different sizes collide head-on, without gravity.

The contact law is calibrated so that a head-on impact gives back the restitution
coefficient e of the species (for a pair of species, the geometric mean of theirs):
the speed of separation after the impact is e times the speed of approach, and the
contact forces, equal and opposite, conserve the momentum m_1 v_1 + m_2 v_2.

Run it as ``python examples/two_spheres.py``; it prints both.
"""
from coupling import Simulation, Species

RESTITUTION = 0.8
LARGE = Species("large", diameter=4.0e-3, density=2500.0, restitution=RESTITUTION, friction=0.3,
                normal_stiffness=1.0e4)
SMALL = Species("small", diameter=2.0e-3, density=2500.0, restitution=RESTITUTION, friction=0.3,
                normal_stiffness=1.0e4)
#: the spheres approach at 1.5 m/s from a gap of 0.2 mm along x
SPEEDS = (0.5, -1.0)
GAP = 2.0e-4
#: about 1,000 steps per contact (it lasts about 0.1 ms): the restitution to 0.1 %
TIME_STEP = 1.0e-7
DURATION = 5.0e-4


def main() -> dict:
    """Run the collision; returns the measured restitution and momenta [kg m/s]."""
    sim = Simulation([LARGE, SMALL], dt=TIME_STEP, gravity=(0.0, 0.0, 0.0))
    touching = 0.5 * (LARGE.diameter + SMALL.diameter)
    sim.add_particles(["large", "small"], positions=[[0.0, 0.0, 0.0], [touching + GAP, 0.0, 0.0]],
                      velocities=[[SPEEDS[0], 0.0, 0.0], [SPEEDS[1], 0.0, 0.0]])
    masses = (LARGE.mass, SMALL.mass)
    before = sim.state()["velocity"][:, 0]
    sim.run(duration=DURATION)
    after = sim.state()["velocity"][:, 0]
    return {"restitution": float((after[1] - after[0]) / (before[0] - before[1])),
            "expected restitution": RESTITUTION,
            "momentum before": float(masses[0] * before[0] + masses[1] * before[1]),
            "momentum after": float(masses[0] * after[0] + masses[1] * after[1]),
            "contacts after": len(sim.contacts().overlap)}


if __name__ == "__main__":
    result = main()
    print(f"restitution {result['restitution']:.5f} (the species' {result['expected restitution']}); "
          f"momentum {result['momentum before']:.6e} kg m/s before, {result['momentum after']:.6e} after")
