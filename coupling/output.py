"""Output at the edge: particle snapshots for ParaView (meshio) and PNG views.

A run writes into its own folder (never into an existing one):

* ``particles_NNNNNN.vtu`` — one VTU per snapshot, each particle a vertex with point
  data ``id``, ``species``, ``radius``, ``velocity``, ``angular_velocity``;
* ``particles.pvd`` — the time series (open it in ParaView; use the Glyph filter with
  ``radius`` as scale, factor 2, to see spheres);
* ``bed.png`` — end view (y–z) and top view (x–y) of the bed at the end.

Every file is written to a temporary name and renamed, so none is ever half-written.
"""
from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np


def check_out_folder(base: str | os.PathLike) -> Path:
    """``base`` as an output folder: new, or an empty folder, below folders only; else a
    FileExistsError saying what it is (nothing is created here)."""
    path = Path(base)
    allowed = "choose a new or empty folder (nothing was overwritten)"
    for parent in reversed(path.parents):
        if parent.exists() and not parent.is_dir():
            raise FileExistsError(f"--out {str(path)!r} lies below {str(parent)!r}, which is a file; {allowed}")
    if path.exists() and not path.is_dir():
        raise FileExistsError(f"--out {str(path)!r} is a file; {allowed}")
    if path.is_dir():
        try:
            empty = not any(path.iterdir())
        except OSError as exc:
            raise FileExistsError(f"--out {str(path)!r} cannot be read ({exc.strerror}); {allowed}") from None
        if not empty:
            raise FileExistsError(f"output folder {str(path)!r} exists and is not empty; "
                                  "choose a new one (nothing was overwritten)")
    return path


def new_run_folder(base: str | os.PathLike | None, name: str) -> Path:
    """A fresh folder: ``base`` itself if it does not exist yet, else ``base/name-TIME[-k]``."""
    if base is not None:
        path = check_out_folder(base)
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise FileExistsError(f"--out {str(path)!r} cannot be made ({exc.strerror}); choose a folder "
                                  "where this user may write") from None
        return path
    root = Path("bfcdem-output")
    stamp = time.strftime("%Y%m%d-%H%M%S")
    path = root / f"{name}-{stamp}"
    k = 1
    while path.exists():
        k += 1
        path = root / f"{name}-{stamp}-{k}"
    path.mkdir(parents=True)
    return path


def _atomic(path: Path, write):
    tmp = path.with_name(path.name + ".tmp")
    write(tmp)
    os.replace(tmp, path)


class SnapshotWriter:
    """Writes particle snapshots and keeps the .pvd series index current."""

    def __init__(self, folder: Path, species_names: list[str]):
        self.folder = Path(folder)
        self.species_names = species_names
        self.entries: list[tuple[float, str]] = []

    def write(self, time_s: float, state: dict) -> Path:
        import meshio
        n = len(state["ids"])
        name = f"particles_{len(self.entries):06d}.vtu"
        mesh = meshio.Mesh(
            points=state["position"],
            cells=[("vertex", np.arange(n, dtype=np.int64).reshape(-1, 1))],
            point_data={"id": state["ids"].astype(np.int64), "species": state["species"].astype(np.int32),
                        "radius": state["radius"], "velocity": state["velocity"],
                        "angular_velocity": state["angular_velocity"]},
        )
        _atomic(self.folder / name, lambda p: meshio.write(p, mesh, file_format="vtu"))
        self.entries.append((time_s, name))
        self._write_pvd()
        return self.folder / name

    def _write_pvd(self):
        lines = ['<?xml version="1.0"?>',
                 '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">', "  <Collection>"]
        lines += [f'    <DataSet timestep="{t:.9g}" group="" part="0" file="{f}"/>' for t, f in self.entries]
        lines += ["  </Collection>", "</VTKFile>", ""]
        text = "\n".join(lines)
        _atomic(self.folder / "particles.pvd", lambda p: p.write_text(text))


def read_snapshot(path) -> dict:
    """A snapshot back as arrays (``position`` plus the point data)."""
    import meshio
    m = meshio.read(path)
    out = {"position": np.asarray(m.points)}
    out.update({k: np.asarray(v) for k, v in m.point_data.items()})
    return out


def bed_png(path: Path, state: dict, species_names: list[str], drum=None, title: str = "") -> Path:
    """End view (looking along the drum axis) and top view of the particles."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import EllipseCollection

    x, y, z = state["position"].T
    r = state["radius"]
    sp = state["species"]
    colors = plt.get_cmap("tab10")(sp % 10)
    fig, (ax_end, ax_top) = plt.subplots(1, 2, figsize=(11, 4.6),
                                         gridspec_kw={"width_ratios": [1, 1.6]})
    for ax, (u, v), labels in ((ax_end, (y, z), ("y [mm]", "z [mm]")), (ax_top, (x, y), ("x [mm]", "y [mm]"))):
        order = np.argsort(z if ax is ax_top else x)     # nearer particles drawn last
        ec = EllipseCollection(2e3 * r[order], 2e3 * r[order], 0, units="xy",
                               offsets=np.column_stack([1e3 * u[order], 1e3 * v[order]]),
                               offset_transform=ax.transData, facecolors=colors[order],
                               edgecolors="k", linewidths=0.2)
        ax.add_collection(ec)
        ax.set_xlabel(labels[0])
        ax.set_ylabel(labels[1])
        ax.set_aspect("equal")
    if drum is not None:
        R, H = 500 * drum.diameter, 500 * drum.length
        t = np.linspace(0, 2 * np.pi, 200)
        ax_end.plot(R * np.cos(t), R * np.sin(t), "k-", lw=1)
        ax_top.plot([-H, H, H, -H, -H], [-R, -R, R, R, -R], "k-", lw=1)
        ax_end.set_xlim(-1.05 * R, 1.05 * R)
        ax_end.set_ylim(-1.05 * R, 1.05 * R)
        ax_top.set_xlim(-1.03 * H, 1.03 * H)
        ax_top.set_ylim(-1.05 * R, 1.05 * R)
    else:
        for ax in (ax_end, ax_top):
            ax.autoscale_view()
    ax_end.set_title("end view (along x)")
    ax_top.set_title("top view (from +z)")
    handles = [plt.Line2D([], [], marker="o", ls="", color=plt.get_cmap("tab10")(k % 10), label=nm)
               for k, nm in enumerate(species_names) if np.any(sp == k)]
    ax_top.legend(handles=handles, loc="upper right", fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    _atomic(Path(path), lambda p: fig.savefig(p, dpi=110, format="png"))
    plt.close(fig)
    return Path(path)
