"""`rvlp dem movie`: a sedimentation from its start to rest as a GIF (or MP4 with ffmpeg).

The run is `settle()` itself (same start, model, parameters: same minimum as `rvlp dem settle`);
the frames are recorded by re-integrating it with `trajectory()`, which takes bitwise the same
steps.  Frame times are spaced quadratically (t_k = T (k/K)^2), so the fall and the first
impacts, a few tau of a run that then rings down for tens of tau, get most of the frames.  Disks
are coloured by speed (log scale), every frame shows t and the kinetic energy; the last frames
hold the state at rest with its force network (line width ~ F_n).
"""
from __future__ import annotations

import math
import os
import shutil
import time
from dataclasses import dataclass

import numpy as np

from rvlp_hpc.dem.model import MOMENT_OF_INERTIA, ContactModel, SettleParams
from rvlp_hpc.dem.sediment import settle, trajectory
from rvlp_hpc.errors import UserError
from rvlp_hpc.outfiles import replaced_atomically

MAX_RECORD_BYTES = 400e6     # the fine trajectory record the frames are picked from


@dataclass(frozen=True)
class MovieParams:
    frames: int = 100          # frame budget: all frames of the movie, the hold included
    hold: int = 20             # of which: the state at rest with its force network
    fps: float = 15.0
    dpi: int = 72
    min_speed: float = 1e-3    # sqrt(gD); the bottom of the log colour scale

    def __post_init__(self):
        for name in ("frames", "hold", "dpi"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
                raise UserError(f"{name} must be an integer, got {v!r}")
        if self.frames < 3 or self.frames > 2000:
            raise UserError(f"frames must be between 3 and 2000, got {self.frames}")
        if not 0 <= self.hold <= self.frames - 2:
            raise UserError(f"hold must be between 0 and frames - 2 = {self.frames - 2}, got {self.hold}")
        if not (math.isfinite(self.fps) and 0 < self.fps <= 60):
            raise UserError(f"fps must be in (0, 60], got {self.fps!r}")
        if not 20 <= self.dpi <= 300:
            raise UserError(f"dpi must be between 20 and 300, got {self.dpi}")
        if not (math.isfinite(self.min_speed) and self.min_speed > 0):
            raise UserError(f"min_speed must be > 0, got {self.min_speed!r}")


def writer_for(path: str):
    """The matplotlib writer class for ``path``'s extension (UserError if unusable here)."""
    from matplotlib import animation
    ext = os.path.splitext(path)[1].lower()
    if ext == ".gif":
        return animation.PillowWriter
    if ext == ".mp4":
        if shutil.which("ffmpeg") is None:
            raise UserError(f"{path}: writing .mp4 needs ffmpeg on PATH (not found); write a .gif instead")
        return animation.FFMpegWriter
    raise UserError(f"{path}: the movie must be a .gif or an .mp4 file")


def frame_steps(total_steps: int, n_frames: int) -> np.ndarray:
    """Distinct steps 0 = s_0 < ... <= total_steps, quadratically spaced, at most ``n_frames``."""
    k = np.arange(n_frames) / max(n_frames - 1, 1)
    return np.unique(np.round(total_steps * k ** 2).astype(np.int64))


def kinetic_energy(rec: np.ndarray) -> np.ndarray:
    """Total kinetic energy (mgD), translation and rotation, of records (..., n, 6)."""
    return 0.5 * np.sum(rec[..., 2] ** 2 + rec[..., 3] ** 2 + MOMENT_OF_INERTIA * rec[..., 4] ** 2, axis=-1)


def sedimentation_frames(start, model: ContactModel, *, width: float, params: SettleParams, n_frames: int):
    """(settle result, steps [F], states [F, n, 6]) of F <= n_frames frames from start to rest."""
    res = settle(start, model, width=width, params=params)
    if res.status == "unstable":
        raise UserError(f"the sedimentation is unstable ({res.message}): no movie of it")
    steps = frame_steps(res.steps, n_frames)
    n = res.positions.shape[0]
    # record at the finest frame spacing (the first), pick the frames from it
    every = max(1, int(np.min(np.diff(steps)))) if steps.size > 1 else max(1, res.steps)
    if res.steps // every * n * 48 > MAX_RECORD_BYTES:
        raise UserError(f"a movie of {n} disks over {res.steps} steps needs too large a record; use fewer frames")
    _, rec = trajectory(start, model, int(res.steps), every=every, width=width, params=params)
    states = np.zeros((steps.size, n, 6))
    states[0, :, :2] = np.asarray(start, float)          # the start, at rest
    for f in range(1, steps.size):
        r = min(int(round(steps[f] / every)), rec.shape[0]) - 1
        states[f] = rec[r]
        steps[f] = (r + 1) * every
    return res, steps, states


def make_movie(start, model: ContactModel, out: str, *, width: float = 4.0,
               params: SettleParams = SettleParams(), movie: MovieParams = MovieParams(), label: str = "") -> dict:
    """Write the movie to ``out`` (via a temporary file, renamed at the end); returns figures of it."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import cm, colors

    from rvlp_hpc.dem.plot import draw_state

    writer_cls = writer_for(out)
    t0 = time.perf_counter()
    res, steps, states = sedimentation_frames(start, model, width=width, params=params,
                                              n_frames=movie.frames - movie.hold)
    t_sim = time.perf_counter() - t0
    speed = np.hypot(states[..., 2], states[..., 3])
    vmax = max(float(speed.max()), 10 * movie.min_speed)
    norm = colors.LogNorm(movie.min_speed, vmax, clip=True)
    cmap = matplotlib.colormaps["viridis"]
    ke = kinetic_energy(states)
    ytop = float(np.max(states[..., 1])) + 0.8
    aspect = (ytop + 0.3) / (width + 1.2)
    fig = plt.figure(figsize=(3.6, min(3.0 * aspect, 7.0) + 1.0))
    top = 1 - 0.75 / fig.get_figheight()             # room for the header and the corner text
    ax = fig.add_axes([0.15, 0.08, 0.6, top - 0.1])
    cax = fig.add_axes([0.78, 0.08, 0.04, top - 0.1])
    fig.colorbar(cm.ScalarMappable(norm=norm, cmap=cmap), cax=cax, label="speed / √(gD)")
    head = fig.text(0.02, 0.99, "", va="top", ha="left", fontsize=8)
    corner = fig.text(0.02, 0.99 - 0.3 / fig.get_figheight(), "", va="top", ha="left", fontsize=8,
                      family="monospace")

    def frame(pos, vel, contacts, text, title):
        ax.clear()
        face = None if vel is None else cmap(norm(np.maximum(np.hypot(vel[:, 0], vel[:, 1]), movie.min_speed)))
        wrapped = pos.copy()
        wrapped[:, 0] = np.mod(wrapped[:, 0], width)
        draw_state(ax, wrapped, contacts, width, max_lw=4.0, facecolors=face)
        ax.set_ylim(-0.3, ytop)
        head.set_text(title)
        corner.set_text(text)

    label = f"{label + ': ' if label else ''}N = {res.positions.shape[0]}, μ = {model.mu:g}"
    writer = writer_cls(fps=movie.fps)
    try:
        with replaced_atomically(out) as tmp, writer.saving(fig, tmp, movie.dpi):
            for s, st, e in zip(steps, states, ke):
                frame(st[:, :2], st[:, 2:4], None, f"t = {s * params.dt:5.2f} τ   E_kin = {e:.1e} mgD",
                      label + ", colour: speed")
                writer.grab_frame()
            fmax = float(np.max(res.contacts.fn)) if len(res.contacts) else 0.0
            final_ke = 0.5 * float(np.sum(res.velocities ** 2) + MOMENT_OF_INERTIA * np.sum(res.omegas ** 2))
            for _ in range(movie.hold):
                frame(res.positions, None, res.contacts,
                      f"t = {res.sim_time:5.2f} τ   E_kin = {final_ke:.1e} mgD\n{res.status}, φ = {res.phi:.4f}",
                      label + f", at rest: force network\n(line width ∝ F_n, max {fmax:.1f} mg)")
                writer.grab_frame()
    finally:
        plt.close(fig)
    return {"status": res.status, "phi": res.phi, "steps": res.steps, "sim_time": res.sim_time,
            "frames": int(steps.size + movie.hold), "bytes": os.path.getsize(out), "wall_time": time.perf_counter() - t0,
            "sim_wall_time": t_sim, "result": res, "frame_steps": steps, "frame_states": states}
