"""Pictures of DEM states: disks, the force network (line width ~ |F_n|), the start beneath."""
from __future__ import annotations

import numpy as np


def draw_state(ax, positions, contacts, width, *, start=None, title="", max_lw=6.0, show_floor=True,
               facecolors=None):
    """``facecolors``: one colour per disk (default: all light blue)."""
    from matplotlib.collections import LineCollection, PatchCollection
    from matplotlib.patches import Circle

    def disks(pos, colors=None, **kw):
        patches, fc = [], []
        for k, (x, y) in enumerate(pos):
            for shift in (-width, 0.0, width):        # periodic images that cut into the box
                if -0.5 < x + shift < width + 0.5:
                    patches.append(Circle((x + shift, y), 0.5))
                    fc.append(None if colors is None else colors[k])
        if colors is not None:
            kw["facecolor"] = fc
        ax.add_collection(PatchCollection(patches, **kw))

    if start is not None:
        disks(start, facecolor="none", edgecolor="0.6", linestyle="--", linewidth=0.7)
    disks(positions, colors=facecolors, facecolor=(0.81, 0.88, 0.95, 0.55), edgecolor="#1f4e79", linewidth=0.8)
    if contacts is not None and len(contacts):
        segs, lws, colors = [], [], []
        fmax = max(float(np.max(contacts.fn)), 1e-12)
        for i, j, fn, ft in zip(contacts.i, contacts.j, contacts.fn, contacts.ft):
            a = positions[i]
            if j < 0:
                b = np.array([a[0], 0.0])
            else:
                b = positions[j].copy()
                d = b[0] - a[0]
                b[0] -= width * np.round(d / width)     # draw across the seam as the short bond
            segs.append([a, b])
            lws.append(max_lw * fn / fmax)
            colors.append("#c0392b" if fn > 0 else "0.5")
        ax.add_collection(LineCollection(segs, linewidths=lws, colors=colors, capstyle="round"))
    ymax = max(float(np.max(positions[:, 1])), float(np.max(start[:, 1])) if start is not None else 0) + 0.8
    if show_floor:
        ax.axhline(0.0, color="k", linewidth=1.5)
    ax.axvline(0.0, color="0.4", linewidth=0.6, linestyle=":")
    ax.axvline(width, color="0.4", linewidth=0.6, linestyle=":")
    ax.set_xlim(-0.6, width + 0.6)
    ax.set_ylim(-0.3, ymax)
    ax.set_aspect("equal")
    ax.set_xlabel("x / D")
    ax.set_ylabel("y / D")
    if title:
        ax.set_title(title, fontsize=9)


def show_minimum(data: dict, row: int, out: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rvlp_hpc.dem.io import contacts_of
    from rvlp_hpc.dem.sediment import STATUS_NAMES

    width = float(data["attrs"]["width"])
    pos = data["positions"][row]
    h = float(np.max(pos[:, 1])) + 1
    fig, ax = plt.subplots(figsize=(max(4.0, 1.2 * width), max(4.0, 1.0 * h)))
    c = contacts_of(data, row)
    st = STATUS_NAMES[int(data["status"][row])]
    title = (f"start {int(data['start_id'][row])}: {st}, mu = {float(data['attrs']['mu']):g}, "
             f"phi_f = {float(data['phi'][row]):.4f}, mu_min = {float(data['mu_min'][row]):.3f}\n"
             f"line width ~ |F_n| (max {float(np.max(c.fn)) if len(c) else 0:.2f} mg); dashed: start")
    draw_state(ax, pos, c, width, start=data["start_positions"][row], title=title)
    fig.tight_layout()
    fig.savefig(out, dpi=130)
    plt.close(fig)
