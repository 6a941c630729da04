"""PNG pictures of packs: disks coloured by how they were placed, the measuring band, and (after a
relaxation) the displacement."""
from __future__ import annotations

import numpy as np

from rvlp_hpc.growth.kernels import KIND_ALPHA, KIND_BETA, KIND_FIRST, KIND_SINGLE

COLOURS = {KIND_FIRST: "0.35", KIND_SINGLE: "0.82", KIND_ALPHA: "tab:red", KIND_BETA: "tab:blue"}
LABELS = {KIND_SINGLE: "n = 1", KIND_ALPHA: "bridge α", KIND_BETA: "bridge β"}


def _axes_pack(ax, positions, kind, width, band, title, edge=None):
    import matplotlib.pyplot as plt
    from matplotlib.collections import PatchCollection

    x = positions[:, 0] % width
    y = positions[:, 1]
    patches, faces = [], []
    for xi, yi, k in zip(x, y, kind):
        for shift in ((-width,) if xi > width - 0.5 else ()) + (0.0,) + ((width,) if xi < 0.5 else ()):
            patches.append(plt.Circle((xi + shift, yi), 0.5))
            faces.append(COLOURS[int(k)])
    pc = PatchCollection(patches, facecolors=faces, edgecolors=edge if edge is not None else "0.2",
                         linewidths=0.3 if len(x) < 3000 else 0.0)
    ax.add_collection(pc)
    if band is not None:
        for yy in band:
            ax.axhline(yy, color="k", lw=1.2, ls="--")
    ax.set_xlim(0, width)
    ax.set_ylim(0, float(y.max()) + 1.0)
    ax.set_aspect("equal")
    ax.set_xlabel("x / D")
    ax.set_ylabel("y / D")
    ax.set_title(title, fontsize=9)
    for k, lab in LABELS.items():
        ax.plot([], [], "o", color=COLOURS[k], label=lab)
    if band is not None:
        ax.plot([], [], "k--", label="φ band")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.04 if len(x) > 3000 else -0.12), ncol=4,
              fontsize=7, frameon=False)


def plot_pack(path, positions, kind, width, band=None, title="", max_height=None):
    """One pack.  ``max_height``: show only y <= max_height (tall packs), None = all."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    h = float(positions[:, 1].max()) + 1 if max_height is None else max_height
    fig_w = 8.0
    fig_h = min(max(3.0, fig_w * h / width * 0.9 + 1.0), 14.0)
    fig, ax = plt.subplots(figsize=(fig_w, fig_h))
    _axes_pack(ax, positions, kind, width, band, title)
    if max_height is not None:
        ax.set_ylim(0, max_height)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_before_after(path, before, after, kind, width, band, title_before, title_after, max_height=None):
    """Grown and relaxed pack side by side; the relaxed panel colours disks by displacement."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PatchCollection

    h = float(max(before[:, 1].max(), after[:, 1].max())) + 1 if max_height is None else max_height
    fig_w = 12.0
    fig_h = min(max(3.5, 0.5 * fig_w * h / width * 0.9 + 1.2), 14.0)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(fig_w, fig_h), sharey=True)
    _axes_pack(a1, before, kind, width, band, title_before)
    d = after - before
    d[:, 0] -= width * np.round(d[:, 0] / width)
    disp = np.hypot(d[:, 0], d[:, 1])
    _axes_pack(a2, after, kind, width, band, title_after)
    # outline disks that moved by more than 0.1 D
    moved = disp > 0.1
    if np.any(moved):
        pc = PatchCollection([plt.Circle((xx % width, yy), 0.5) for xx, yy in after[moved]],
                             facecolors="none", edgecolors="k", linewidths=0.9)
        a2.add_collection(pc)
        a2.plot([], [], "o", mfc="none", mec="k", label="moved > 0.1 D")
        a2.legend(loc="upper center", bbox_to_anchor=(0.5, -0.04 if len(after) > 3000 else -0.12),
                  ncol=5, fontsize=7, frameon=False)
    a1.set_ylim(0, h)          # shared y axis: show the taller of the two packs
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_force_network(path, net, fn, kind, title, unbalanced=(), max_height=None):
    """Disks (pale, by kind) and the contact force network: a segment between the centres of every
    contact (to the floor for floor contacts) with line width proportional to the normal force;
    disks that cannot be balanced are outlined in red."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    pos, width = net.positions, net.width
    h = float(pos[:, 1].max()) + 1 if max_height is None else max_height
    fig_w = 8.0
    fig, ax = plt.subplots(figsize=(fig_w, min(max(3.0, fig_w * h / width * 0.9 + 1.0), 14.0)))
    _axes_pack(ax, pos, kind, width, None, title, edge="0.6")
    f = np.nan_to_num(np.asarray(fn, float))
    a = pos[net.i]
    b = a - net.normal * np.where(net.j >= 0, 1.0, 0.5)[:, None]     # the image of j next to i
    keep = f > 1e-9
    lw = 3.0 * f[keep] / max(float(np.percentile(f[keep], 99)) if keep.any() else 1.0, 1e-12)
    segs = np.stack([a[keep], b[keep]], axis=1)
    ax.add_collection(LineCollection(segs, linewidths=np.clip(lw, 0.05, 4.0), colors="k"))
    if len(unbalanced):
        u = np.asarray(unbalanced, int)
        ax.scatter(pos[u, 0], pos[u, 1], s=60, facecolors="none", edgecolors="red", linewidths=1.5,
                   label="unbalanced")
    if max_height is not None:
        ax.set_ylim(0, max_height)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_overlay(path, before, after, width, title, max_height=None):
    """Grown and relaxed pack on one picture: the relaxed disks filled, coloured by their
    displacement (log scale, 1e-4 to 1 D), the grown disks drawn over them as thin outlines, so a
    disk that stayed put sits exactly in its outline."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PatchCollection
    from matplotlib.colors import LogNorm

    d = after - before
    d[:, 0] -= width * np.round(d[:, 0] / width)
    disp = np.clip(np.hypot(d[:, 0], d[:, 1]), 1e-4, 1.0)
    h = float(max(before[:, 1].max(), after[:, 1].max())) + 1 if max_height is None else max_height
    fig_w = 9.0
    fig, ax = plt.subplots(figsize=(fig_w, min(max(3.0, fig_w * h / width * 0.85 + 1.0), 14.0)))
    show = (after[:, 1] < h + 1) | (before[:, 1] < h + 1)
    filled = PatchCollection([plt.Circle((x % width, y), 0.5) for x, y in after[show]], cmap="viridis",
                             norm=LogNorm(1e-4, 1.0), linewidths=0.0)
    filled.set_array(disp[show])
    ax.add_collection(filled)
    ax.add_collection(PatchCollection([plt.Circle((x % width, y), 0.5) for x, y in before[show]],
                                      facecolors="none", edgecolors="k", linewidths=0.35))
    fig.colorbar(filled, ax=ax, fraction=0.03, pad=0.01, label="displacement (D), relaxed vs grown")
    ax.set_xlim(0, width)
    ax.set_ylim(0, h)
    ax.set_aspect("equal")
    ax.set_xlabel("x / D")
    ax.set_ylabel("y / D")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
