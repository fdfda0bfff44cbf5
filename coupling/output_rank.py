"""An output rank: one extra MPI rank that writes the snapshots (the paper's
visualisation process, SPEC §1) while the compute ranks go on.

Each compute rank sends its own particles at every snapshot with non-blocking sends
(numpy buffers, never pickled objects) and waits for them only when it next sends, so
a snapshot costs the compute ranks the packing of their particles, not the writing of
files.  The output rank receives, orders the particles by id and writes the VTU series
and the final PNG views.

At a checkpoint the compute ranks ask the output rank to flush its samples and wait
for its answer, so that the samples up to a checkpoint are on disk with it.
"""
from __future__ import annotations

import numpy as np

from particles.comm import Tag, wait_all
from particles.parallel import FLOAT_FIELDS, INT_FIELDS, _pack, _unpack
from particles.state import PARTICLE_FIELDS, ParticleState

SNAPSHOT, SAMPLE, FLUSH = 1, 2, 4   # what a frame is for (header[2] holds the sum)
FLOAT_WIDTH = sum(PARTICLE_FIELDS[k][1] for k in FLOAT_FIELDS)


class SnapshotSender:
    """The compute side: sends this rank's particles to the output rank."""

    def __init__(self, world, writer_rank: int):
        self.world = world
        self.writer = writer_rank
        self._pending = []

    def _wait(self):
        wait_all([r for r, _ in self._pending])
        self._pending = []

    def send(self, dem, kinds: int = SNAPSHOT):
        """This rank's particles, for a snapshot (VTU), a sample (analysis) or both."""
        self._wait()
        local = dem.owned_snapshot()
        f, i = _pack(local, np.arange(local.n))
        header = np.array([dem.time, float(local.n), float(kinds)])
        for buf, tag in ((header, Tag.OUTPUT_HEADER), (f, Tag.OUTPUT_FLOATS), (i, Tag.OUTPUT_INTS)):
            self._pending.append((self.world.Isend(buf, dest=self.writer, tag=tag), buf))

    def flush(self, dem, first_compute_rank: bool):
        """Have the output rank write its samples so far; the first compute rank waits
        for it (collective over the compute ranks, at checkpoints only)."""
        self._wait()
        header = np.array([dem.time, 0.0, float(FLUSH)])
        f, i = np.empty((0, FLOAT_WIDTH)), np.empty((0, len(INT_FIELDS)), np.int64)
        for buf, tag in ((header, Tag.OUTPUT_HEADER), (f, Tag.OUTPUT_FLOATS), (i, Tag.OUTPUT_INTS)):
            self.world.Send(buf, dest=self.writer, tag=tag)
        if first_compute_rank:
            done = np.empty(1)
            self.world.Recv(done, source=self.writer, tag=Tag.OUTPUT_FLUSHED)

    def close(self):
        """End the output rank's loop, and wait until it has written its last files: a
        compute rank that ended first with a non-zero code (a stopped run) would have the
        launcher kill the output rank in the middle of them."""
        self._wait()
        end = np.array([0.0, 0.0, -1.0])
        self.world.Send(end, dest=self.writer, tag=Tag.OUTPUT_HEADER)
        done = np.empty(1)
        self.world.Recv(done, source=self.writer, tag=Tag.OUTPUT_CLOSED)


def run_writer(world, compute_ranks: list[int], folder, species_names, drum=None, title="",
               recorder=None) -> int:
    """The output rank's loop: receive and write snapshots (and samples into ``recorder``)
    until the compute ranks end."""
    from .output import SnapshotWriter, bed_png

    writer = SnapshotWriter(folder, species_names)
    last = None
    while True:
        headers = {}
        for r in compute_ranks:
            h = np.empty(3)
            world.Recv(h, source=r, tag=Tag.OUTPUT_HEADER)
            headers[r] = h
        if any(h[2] < 0 for h in headers.values()):
            break
        parts = []
        for r in compute_ranks:
            n = int(headers[r][1])
            f = np.empty((n, FLOAT_WIDTH))
            i = np.empty((n, len(INT_FIELDS)), np.int64)
            world.Recv(f, source=r, tag=Tag.OUTPUT_FLOATS)
            world.Recv(i, source=r, tag=Tag.OUTPUT_INTS)
            parts.append(_unpack(f, i))
        st = ParticleState.concatenate(parts)
        st = st.take(np.argsort(st.ids, kind="stable"))
        frame = {"ids": st.ids, "species": st.species, "radius": st.radius, "position": st.position,
                 "velocity": st.velocity, "angular_velocity": st.angular_velocity}
        kinds = int(headers[compute_ranks[0]][2])
        t = float(headers[compute_ranks[0]][0])
        if kinds & SAMPLE and recorder is not None:
            recorder.add(t, frame)
        if kinds & SNAPSHOT:
            last = frame
            writer.write(t, last)
        if kinds & FLUSH:
            if recorder is not None:
                recorder.flush()
            world.Send(np.ones(1), dest=compute_ranks[0], tag=Tag.OUTPUT_FLUSHED)
    if recorder is not None:
        recorder.flush()
    if last is not None:
        bed_png(folder / "bed.png", last, species_names, drum=drum, title=title)
    return 0


def release(world, compute_ranks: list[int]):
    """Tell the compute ranks, waiting in :meth:`SnapshotSender.close`, that the output
    rank has written everything and they may end."""
    for r in compute_ranks:
        world.Send(np.ones(1), dest=r, tag=Tag.OUTPUT_CLOSED)
