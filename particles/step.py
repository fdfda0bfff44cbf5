"""The one compiled step loop, serial and parallel alike.

A serial run is a rank with no peers: the displacement reduction and the ghost refresh
are skipped.  A parallel rank calls MPI from compiled code
(``particles.comm.EntryPoints``) so that stretches of steps stay inside one numba call.
Per step:

1. kick and drift the owned particles (``integrate.kick_drift``);
2. post the ghost refresh: the exchange regions' new kinematics, written into a window
   of memory the peers read (``comm.SharedWindow``) where the ranks share a machine,
   else one message each way per peer;
3. meanwhile agree on the largest displacement since the last list build (a reduction
   over the ranks of the fastest speed bounds it; the displacements are measured and
   reduced only when that bound may be past the limit); past half the skin (less where
   moving triangles have used it up: ``rebuild_limit2``) the loop stops, and the lists
   are rebuilt in Python;
4. read the ghosts (from the window, or once the messages are in); list the near
   entries anew when the particles may have closed the near skin
   (``contact.keep_near_entries``, each rank its own, all at the same step); place
   moving triangles at the step's time;
5. evaluate every pair, those with ghosts among them, and the wall contacts.

The ranks meet once a step, in the reduction, while the ghosts travel.  Evaluating the
owned pairs during the refresh and those with ghosts after it would make a second
meeting, at which a rank waits for the other's slowest moment; on a shared machine that
cost more than the overlap won (the refresh takes tens of microseconds a step).  The
window makes the refresh one copy each way instead of the messages' three or four,
with the reduction as the meeting that says the rows are there.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from .contact import keep_near_entries, pair_forces
from .integrate import bound_may_pass, kick_drift, largest_displacement2
from .walls import place_moving_triangles, wall_forces


@njit(cache=True)
def gather_kinematics(bodies, rows, out, at):
    """The kinematics of ``rows`` (an exchange region) into ``out`` from ``at`` on, 9
    doubles a row."""
    for m in range(rows.shape[0]):
        r = rows[m]
        o = at + 9 * m
        for c in range(3):
            out[o + c] = bodies.position[r, c]
            out[o + 3 + c] = bodies.velocity[r, c]
            out[o + 6 + c] = bodies.angular_velocity[r, c]


@njit(cache=True)
def scatter_kinematics(data, at, count, start, bodies):
    """``count`` rows of ghost kinematics from ``data[at:]`` into the rows from ``start`` on."""
    for m in range(count):
        r = start + m
        o = at + 9 * m
        for c in range(3):
            bodies.position[r, c] = data[o + c]
            bodies.velocity[r, c] = data[o + 3 + c]
            bodies.angular_velocity[r, c] = data[o + 6 + c]


@njit(cache=True)
def _largest_over_ranks(local, exchange, handles, functions, scratch):
    """(the largest of ``local`` over the ranks, MPI error code); NaN counts as +inf."""
    if exchange.peers.shape[0] == 0:
        return local, 0
    scratch[0] = local if local == local else np.inf
    err = functions.allreduce(scratch[0:].ctypes.data, scratch[1:].ctypes.data, 1, handles.double,
                              handles.op_max, handles.comm)
    return scratch[1], err


@njit(cache=True)
def post_ghost_refresh(bodies, exchange, handles, functions, parity):
    """Send the exchange regions' kinematics: into this rank's half of the shared window
    for the step's ``parity`` (then ``MPI_Win_sync``), or as non-blocking messages, with
    the receives of the ghosts posted first.  Returns (requests posted, MPI error code).

    With a window the next collective is the meeting after which the peers read these
    rows; a rank writes the same half again two steps on, after the next step's meeting,
    which a peer joins only once it has read them."""
    send_start, recv_start = exchange.send_start, exchange.recv_start
    if exchange.window_rows.shape[0] > 0:
        gather_kinematics(bodies, exchange.send_rows, exchange.window_rows,
                          exchange.own_base + parity * exchange.half)
        return 0, functions.win_sync(exchange.window)
    err = 0
    nreq = 0
    for k in range(exchange.peers.shape[0]):
        count = recv_start[k + 1] - recv_start[k]
        if count > 0:
            err |= functions.irecv(exchange.recv_buffer[9 * recv_start[k]:].ctypes.data, 9 * count, handles.double,
                                   exchange.peers[k], handles.tag, handles.comm,
                                   exchange.requests[nreq:].ctypes.data)
            nreq += 1
    for k in range(exchange.peers.shape[0]):
        a, b = send_start[k], send_start[k + 1]
        gather_kinematics(bodies, exchange.send_rows[a:b], exchange.send_buffer, 9 * a)
        if b > a:
            err |= functions.isend(exchange.send_buffer[9 * a:].ctypes.data, 9 * (b - a), handles.double,
                                   exchange.peers[k], handles.tag, handles.comm,
                                   exchange.requests[nreq:].ctypes.data)
            nreq += 1
    return nreq, err


@njit(cache=True)
def finish_ghost_refresh(bodies, exchange, functions, nreq, parity):
    """The ghosts' kinematics into their rows: read from the peers' halves of the window
    for ``parity`` (after a collective the peers joined once they had written them), or
    once the messages are in.  Returns the MPI error code."""
    recv_start = exchange.recv_start
    if exchange.window_rows.shape[0] > 0:
        err = functions.win_sync(exchange.window)
        for k in range(exchange.peers.shape[0]):
            scatter_kinematics(exchange.window_rows, exchange.peer_base[k] + parity * exchange.half,
                               recv_start[k + 1] - recv_start[k], exchange.n_owned + recv_start[k], bodies)
        return err
    err = 0
    if nreq > 0:
        err = functions.waitall(nreq, exchange.requests.ctypes.data, exchange.statuses.ctypes.data)
    if err == 0:
        scatter_kinematics(exchange.recv_buffer, 0, recv_start[-1], exchange.n_owned, bodies)
    return err


@njit(cache=True)
def rebuild_limit2(motion, step):
    """The squared particle displacement since the last build past which the lists must
    be rebuilt at ``step``: (skin/2)², and, where triangles move, at most (skin − d_w)²
    with d_w their largest displacement since (wall_speed × the time since): a wall
    candidate is listed within r + skin, and its gap closes by at most d_p + d_w."""
    if motion.wall_speed == 0.0:
        return motion.half_skin2
    left = min(0.5 * motion.skin, motion.skin - motion.wall_speed * ((step - motion.build_step) * motion.dt))
    return left * left if left > 0.0 else -1.0


@njit(cache=True)
def _must_rebuild(bodies, motion, fastest2, step, exchange, handles, functions, scratch):
    """(whether a particle anywhere has moved past the rebuild limit at ``step``, or has
    a position or spin that is not finite; the fastest speed anywhere; MPI error code).
    The displacements are measured only when the bound on them from the fastest speeds
    may be past it (``integrate.bound_may_pass``): the answer, and so the steps of the
    rebuilds, are those of measuring every step."""
    m = exchange.n_owned
    speed, err = _largest_over_ranks(np.sqrt(fastest2), exchange, handles, functions, scratch)
    if err != 0:
        return False, speed, err
    if not speed < np.inf:             # a particle somewhere is not finite: every rank stops
        return True, speed, 0
    limit2 = rebuild_limit2(motion, step)
    if not bound_may_pass(motion, speed, limit2):
        return False, speed, 0
    worst, err = _largest_over_ranks(largest_displacement2(bodies, motion, m), exchange, handles, functions,
                                     scratch)
    motion.moved[0] = np.sqrt(worst)
    return not worst < limit2, speed, err


@njit(cache=True)
def advance(n_steps, first_kick, bodies, sums, motion, pairs, pair_law, walls, wall_law, exchange, handles,
            functions):
    """Up to ``n_steps`` whole steps without leaving compiled code (module docstring).

    Stops, as every rank does at the same step, when a particle anywhere has moved half
    the skin (or is not finite): the lists must be rebuilt.  Returns (steps taken,
    forces computed for the last step, contacts, wall contacts, forces beyond the limit,
    MPI error code)."""
    scratch = np.zeros(2)
    m = exchange.n_owned
    peers = exchange.peers.shape[0] > 0
    dt = motion.dt
    kick = first_kick
    nc = 0
    nw = 0
    moving = walls.moving.shape[0] > 0
    for step in range(n_steps):
        fastest2 = kick_drift(bodies, sums, motion, kick, m)
        kick = dt
        now = motion.step + step + 1
        nreq, posted = 0, 0
        if peers:
            nreq, posted = post_ghost_refresh(bodies, exchange, handles, functions, now & 1)
        rebuild, fastest, err = _must_rebuild(bodies, motion, fastest2, now, exchange, handles, functions,
                                              scratch)
        err |= posted
        if peers:
            err |= finish_ghost_refresh(bodies, exchange, functions, nreq, now & 1)
        if err != 0:
            return step + 1, False, nc, nw, 0, err
        if rebuild:
            return step + 1, False, nc, nw, 0, 0
        # from the fastest speed of all the ranks, so that they list their near entries
        # anew at the same step and none waits for another's pass
        keep_near_entries(bodies, pairs, fastest, dt, motion.near_skin)
        if moving:
            place_moving_triangles(walls.element_params, walls.moving, walls.reference,
                                   now * dt)
        sums.rows[m:] = 0              # forces on ghosts are their owners' business
        nc, bad = pair_forces(bodies, sums, pairs, pair_law, dt)
        nw, bad_w = wall_forces(bodies, sums, walls, wall_law, dt)
        if bad + bad_w:
            return step + 1, True, nc, nw, bad + bad_w, 0
    return n_steps, True, nc, nw, 0, 0

