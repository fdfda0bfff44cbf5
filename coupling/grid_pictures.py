"""Pictures of the generated grids (docs/img/grid_*.png).

    python -m coupling.grid_pictures [docs/img]

matplotlib is imported only here and only when the pictures are drawn.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from grids import builders
from grids.walls import boundary_triangles


def _colours(n):
    import matplotlib.pyplot as plt
    cmap = plt.get_cmap("tab10")
    return [cmap(i % 10) for i in range(n)]


def _draw_lines(ax, pts2d, colour, lw=0.6):
    """Grid lines of a 2-D node array (ni, nj, 2)."""
    for i in range(pts2d.shape[0]):
        ax.plot(pts2d[i, :, 0], pts2d[i, :, 1], color=colour, lw=lw)
    for j in range(pts2d.shape[1]):
        ax.plot(pts2d[:, j, 0], pts2d[:, j, 1], color=colour, lw=lw)


def drum_picture(path):
    import matplotlib.pyplot as plt
    g = builders.drum()
    fig, (a0, a1) = plt.subplots(1, 2, figsize=(9, 4.2), constrained_layout=True,
                                 gridspec_kw={"width_ratios": [1, 1.7]})
    section = [b for b in g.blocks if b.group == "s0"]
    for b, c in zip(section, _colours(len(section)), strict=True):
        _draw_lines(a0, b.nodes[:, :, 0, 1:], c)
    th = np.linspace(0, 2 * np.pi, 400)
    a0.plot(0.025 * np.cos(th), 0.025 * np.sin(th), "k--", lw=0.5)
    a0.set_aspect("equal")
    a0.set_title("drum cross-section (y–z): O-grid, 5 blocks", fontsize=9)
    a0.set_xlabel("y [m]")
    a0.set_ylabel("z [m]")
    groups = list(g.groups)
    cols = _colours(len(groups))
    for b in g.blocks:
        if b.name.endswith("ring1") or b.name.endswith("ring3"):  # the x–z mid plane y = 0
            _draw_lines(a1, b.nodes[:, b.shape[1] // 2, :, :][:, :, [0, 2]], cols[groups.index(b.group)])
        if b.name.endswith("core"):  # core: i along y, so its y = 0 plane is i = mid
            _draw_lines(a1, b.nodes[b.shape[0] // 2, :, :, :][:, :, [0, 2]], cols[groups.index(b.group)])
    a1.set_aspect("equal")
    a1.set_title(f"axial section (x–z, y = 0): {len(groups)} axial sub-blocks, {g.n_cells:,} cells", fontsize=9)
    a1.set_xlabel("x [m]")
    fig.savefig(path, dpi=130)
    plt.close(fig)


def _surface_picture(g, title, path, elev=25, azim=-60):
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection
    tris = boundary_triangles(g, ("wall", "inlet", "outlet"))
    fig = plt.figure(figsize=(7, 5.5), constrained_layout=True)
    ax = fig.add_subplot(projection="3d")
    cols = _colours(len(g.groups))
    groups = list(g.groups)
    face_cols = [cols[groups.index(g.blocks[b].group)] for b in tris.block]
    kinds = [g.blocks[b].faces[("imin", "imax", "jmin", "jmax", "kmin", "kmax")[f]].kind
             for b, f in zip(tris.block, tris.face, strict=True)]
    alpha = [0.25 if k == "wall" else 0.8 for k in kinds]
    col = [(*c[:3], a) for c, a in zip(face_cols, alpha, strict=True)]
    ax.add_collection3d(Poly3DCollection(tris.vertices, facecolors=col, edgecolors=(0, 0, 0, 0.35), linewidths=0.2))
    lo, hi = g.bounds
    centre, span = 0.5 * (lo + hi), (hi - lo).max() / 2
    ax.set_xlim(centre[0] - span, centre[0] + span)
    ax.set_ylim(centre[1] - span, centre[1] + span)
    ax.set_zlim(centre[2] - span, centre[2] + span)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=elev, azim=azim)
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")
    ax.set_title(f"{title}: {len(g.blocks)} blocks, {g.n_cells:,} cells (walls translucent, "
                 f"inlets/outlets opaque; colour = sub-block)", fontsize=9)
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main(argv=None):
    import matplotlib
    matplotlib.use("Agg")
    out = Path((argv or sys.argv[1:] or ["docs/img"])[0])
    out.mkdir(parents=True, exist_ok=True)
    drum_picture(out / "grid_drum.png")
    _surface_picture(builders.pipe_bend(), "pipe bend", out / "grid_bend.png", elev=35, azim=-120)
    _surface_picture(builders.t_junction(), "T-junction", out / "grid_tjunction.png", elev=20, azim=-55)
    print(f"wrote {out}/grid_drum.png, grid_bend.png, grid_tjunction.png")


if __name__ == "__main__":
    main()
