"""Glass beads settling in the upward laminar flow of water in a vertical pipe.

One-way coupling: the water's Poiseuille flow u_f(r) = 2Ū (1 − r²/R²) along the pipe
pushes the beads (Schiller–Naumann drag and buoyancy; the damping torque spins them up
to the fluid's rotation, and without a lift law nothing pushes them across the pipe).
Gravity points down the pipe axis, so after a few response times each bead moves with
the flow at its radius less its terminal settling velocity v_t, the root of

    (ρ_p − ρ_f) V g = 3π μ d f(Re_p) v_t,     f = 1 + 0.15 Re_p^0.687  (Re_p ≈ 4.6 here).

Near the axis the flow is faster than v_t and carries the beads up and out through the
outlet; near the wall they sink towards the inlet.  The pipe's grid gives the walls and
the openings; the flow is the analytic profile itself (``method="exact"``).

Run it as ``python examples/pipe_settling.py``; it prints each bead's slip and speed.
"""
import numpy as np

import fluid
import grids
from coupling import Simulation, Species

RADIUS = 2.0e-3                 # pipe radius R [m]
LENGTH = 8.0e-3                 # pipe length: inlet at x = 0 (bottom), outlet at x = L (top)
MEAN_VELOCITY = 0.02            # Ū [m/s]: centreline 0.04 m/s, pipe Reynolds number 80
GLASS = Species("glass", diameter=2.0e-4, density=2500.0, restitution=0.9, friction=0.3,
                normal_stiffness=1.0)
#: release radii of the beads, as fractions of R (at x = L/2, at angles 0, 120, 240 degrees)
RELEASE_RADII = (0.0, 0.4, 0.8)
TIME_STEP = 1.0e-5
DURATION = 0.3
#: the response time of the drag is about 4 ms here: terminal after 0.05 s
SETTLED = 0.05
SAMPLE_STEPS = 100


def release_positions() -> np.ndarray:
    angles = np.radians([0.0, 120.0, 240.0])[: len(RELEASE_RADII)]
    r = np.asarray(RELEASE_RADII) * RADIUS
    return np.stack([np.full(len(r), 0.5 * LENGTH), r * np.cos(angles), r * np.sin(angles)], axis=1)


def main() -> dict:
    """Run the study; returns per bead (by id) its radius, terminal slip and rise speed,
    the flow's speed there, and the exits through the pipe's ends."""
    flow = fluid.PoiseuilleFlow(RADIUS, MEAN_VELOCITY, axis=(1.0, 0.0, 0.0))
    sim = Simulation([GLASS], dt=TIME_STEP, gravity=(-9.81, 0.0, 0.0))
    sim.add_grid(grids.pipe(radius=RADIUS, length=LENGTH, cells_around=16, cells_radial=2, cells_axial=8))
    sim.add_fluid(fluid.WATER, flow, drag="schiller-naumann", lift="none", torque="stokes", method="exact")
    sim.add_particles("glass", positions=release_positions())
    track = {}                  # id -> [(t, x)] after the beads have settled

    def record(s):
        if s.time >= SETTLED - 1e-12:
            st = s.state()
            for pid, x in zip(st["ids"], st["position"][:, 0], strict=True):
                track.setdefault(int(pid), []).append((s.time, float(x)))

    sim.every(SAMPLE_STEPS, record)
    sim.run(duration=DURATION)
    st = sim.state()
    beads = {}
    for pid, x, v in zip(st["ids"], st["position"], st["velocity"], strict=True):
        t, axial = np.array(track[int(pid)]).T
        beads[int(pid)] = {"radius": float(np.hypot(x[1], x[2])), "slip": float(flow.velocity(x)[0] - v[0]),
                           "rise speed": float((axial[-1] - axial[0]) / (t[-1] - t[0])),
                           "flow speed": float(flow.velocity(x)[0])}
    exits = [{"id": pid, "time": t, "x": float(x[0]), "speed": float(v[0])} for t, pid, x, v in sim.exits]
    return {"beads": beads, "exits": exits, "particles left": sim.n_particles}


if __name__ == "__main__":
    result = main()
    for pid, b in result["beads"].items():
        print(f"bead {pid} at r = {b['radius'] * 1e3:.2f} mm: slip {b['slip'] * 1e3:.3f} mm/s, rises at "
              f"{b['rise speed'] * 1e3:.3f} mm/s in a flow of {b['flow speed'] * 1e3:.3f} mm/s")
    for e in result["exits"]:
        print(f"bead {e['id']} left at t = {e['time']:.3f} s through the {'outlet' if e['x'] > LENGTH else 'inlet'}")
