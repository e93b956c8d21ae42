"""Figures and animations of deformed bodies (matplotlib, no screen needed).

Surfaces are drawn from the element interpolation itself (``family.points``), so a bicubic
plate is shown as the smooth surface the model computes, not as straight lines between nodes.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np


def _mpl():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def body_surfaces(model, q: np.ndarray, n: int = 6) -> list[tuple[str, np.ndarray]]:
    """Per element group: ``("plate", (nel, n, n, 3))`` grids or ``("line", (nel, n, dim))`` polylines."""
    out = []
    Q = np.asarray(q).reshape(model.nscalar, model.dim)
    for g in model.groups:
        fam = g.family
        name = type(fam).__name__
        if name == "RigidBody":
            continue
        X = Q[g.scalar_conn]
        pts = fam.points(X, n)
        if name == "Plate":
            out.append(("plate", pts.reshape(fam.nel, n, n, 3)))
        else:
            out.append(("line", pts))
    return out


def draw(ax, model, q, *, color="C0", alpha=0.85, n=6, label=None, wire=False):
    """Draw the deformed model on a 3D axis."""
    first = True
    for kind, P in body_surfaces(model, q, n):
        if kind == "plate":
            for grid in P:
                if wire:
                    ax.plot_wireframe(grid[..., 0], grid[..., 1], grid[..., 2], color=color,
                                      linewidth=0.6, alpha=alpha)
                else:
                    ax.plot_surface(grid[..., 0], grid[..., 1], grid[..., 2], color=color, alpha=alpha,
                                    linewidth=0.2, edgecolor="k", shade=True)
            if label and first:
                ax.plot([], [], [], color=color, label=label)
                first = False
        else:
            for line in P:
                z = line[:, 2] if line.shape[1] == 3 else np.zeros(len(line))
                ax.plot(line[:, 0], line[:, 1], z, color=color, label=label if first else None)
                first = False


#: margin around the drawn motion, as a fraction of its largest extent
LIMIT_MARGIN = 0.04


def set_equal(ax, pts: np.ndarray) -> None:
    """Equal axes that contain every point (with a small margin), at most 5 ticks each so
    that tick labels do not overlap."""
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    c, r = 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo)) or 1.0
    r *= 1.0 + LIMIT_MARGIN
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_box_aspect((1, 1, 1))
    ax.locator_params(nbins=4)
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    ax.set_zlabel("Z [m]")


def _all_points(model, qs, n: int = 4):
    return np.concatenate([np.concatenate([P.reshape(-1, P.shape[-1])
                                           for _, P in body_surfaces(model, q, n)])
                           for q in qs])


def snapshots_side_by_side(path, panels, times, *, title=None, view=(20, -60)) -> Path:
    """One 3D panel per entry of ``panels`` = [(label, model, q_list)], each showing the
    states at ``times`` overlaid with colours from early (light) to late (dark)."""
    plt = _mpl()
    fig = plt.figure(figsize=(5.2 * len(panels), 5.0))
    allpts = np.concatenate([_all_points(m, qs) for _, m, qs in panels])
    cmap = plt.get_cmap("viridis")
    for k, (label, model, qs) in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), k + 1, projection="3d")
        for j, (q, t) in enumerate(zip(qs, times)):
            draw(ax, model, q, color=cmap(j / max(1, len(qs) - 1)), alpha=0.75,
                 label=f"t = {t:.2f} s")
        set_equal(ax, allpts)
        ax.view_init(*view)
        ax.set_title(label)
        if k == 0:
            ax.legend(loc="upper left", fontsize=7)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def animate(path, panels, times, *, fps: int = 20, view=(20, -60), title=None) -> Path:
    """An animation (GIF) of the panels [(label, model, q_list)] over ``times``."""
    plt = _mpl()
    from matplotlib.animation import FuncAnimation, PillowWriter
    fig = plt.figure(figsize=(5.0 * len(panels), 4.8))
    axes = [fig.add_subplot(1, len(panels), k + 1, projection="3d") for k in range(len(panels))]
    # limits from every frame (a subsample missed the lowest point of the falling plate)
    allpts = np.concatenate([_all_points(m, qs, 3) for _, m, qs in panels])

    def frame(i):
        for ax, (label, model, qs) in zip(axes, panels):
            ax.cla()
            draw(ax, model, qs[i], color="C0")
            set_equal(ax, allpts)
            ax.view_init(*view)
            ax.set_title(f"{label}\nt = {times[i]:.3f} s")
        return []

    anim = FuncAnimation(fig, frame, frames=len(times), blit=False)
    path = Path(path)
    anim.save(path, writer=PillowWriter(fps=fps))
    plt.close(fig)
    return path


def time_series(path, t, series, *, ylabel, title=None, logy=False, ymin=None) -> Path:
    """Lines ``series = [(label, y)]`` over ``t``; the legend sits below the axes, so it never
    hides a line; ``ymin``: lower limit (log plots start at the round-off floor otherwise)."""
    plt = _mpl()
    fig, ax = plt.subplots(figsize=(7.5, 4.2 + 0.22 * len(series)))
    for label, y in series:
        (ax.semilogy if logy else ax.plot)(t, y, label=label)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    if ymin is not None:
        ax.set_ylim(bottom=ymin)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), fontsize=8, ncol=1, frameon=False)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def snapshot_grid(path, panels, times, *, title=None, view=(20, -60)) -> Path:
    """A grid of 3D views: one row per entry of ``panels`` = [(label, model, q_list)], one
    column per time; every view has the same axes, so rows compare directly."""
    plt = _mpl()
    nr, nc = len(panels), len(times)
    fig = plt.figure(figsize=(2.7 * nc, 2.9 * nr + 0.6))
    allpts = np.concatenate([_all_points(m, qs) for _, m, qs in panels])
    for r, (label, model, qs) in enumerate(panels):
        for c, (q, t) in enumerate(zip(qs, times)):
            ax = fig.add_subplot(nr, nc, r * nc + c + 1, projection="3d")
            draw(ax, model, q, color=f"C{r}", alpha=0.9)
            set_equal(ax, allpts)
            ax.view_init(*view)
            ax.tick_params(labelsize=6)
            for lab in (ax.xaxis.label, ax.yaxis.label, ax.zaxis.label):
                lab.set_fontsize(7)
            ax.set_title(f"{label}\nt = {t:.2f} s" if c == 0 else f"t = {t:.2f} s", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
