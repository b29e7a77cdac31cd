"""Pictures of demonstrations and generated trajectories (matplotlib, Agg backend)."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mmfp.tasks.base import TaskData  # noqa: E402

COLORS = plt.get_cmap("tab10").colors


def _save(fig: plt.Figure, out: str | Path) -> Path:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return out


def draw_toy2d(ax: plt.Axes, paths: np.ndarray, geometry, colors: Sequence | None = None, alpha: float = 0.9,
               lw: float = 1.4) -> None:
    """Paths (N, T, 2) over the obstacles, start and goal."""
    for c in geometry.centers:
        ax.add_patch(plt.Circle(c, geometry.radius, color="0.6", zorder=0))
    for i, p in enumerate(paths):
        ax.plot(p[:, 0], p[:, 1], color=None if colors is None else colors[i], alpha=alpha, lw=lw)
    ax.plot(*geometry.start, "ks", ms=7, label="start")
    ax.plot(*geometry.goal, "k*", ms=11, label="goal")
    ax.set_xlim(-1, 1)
    ax.set_ylim(-1, 1)
    ax.set_aspect("equal")


def draw_pouring(ax3d, poses: np.ndarray, colors: Sequence | None = None, frames_every: int = 60,
                 alpha: float = 0.9, linestyles: Sequence | None = None) -> None:
    """Bottle paths (N, T, 4, 4) in 3D with the bottle's axis drawn every ``frames_every`` steps."""
    for i, x in enumerate(poses):
        p = x[:, :3, 3]
        col = None if colors is None else colors[i]
        ls = "-" if linestyles is None else linestyles[i]
        (line,) = ax3d.plot(p[:, 0], p[:, 1], p[:, 2], color=col, alpha=alpha, ls=ls, lw=1.3)
        for t in range(0, len(x), frames_every):
            axis = x[t, :3, 2] * 0.05
            ax3d.plot(*[np.array([p[t, k], p[t, k] + axis[k]]) for k in range(3)], color=line.get_color(), lw=0.8)
    ax3d.set_xlabel("x [m]")
    ax3d.set_ylabel("y [m]")
    ax3d.set_zlabel("z [m]")


def plot_demonstrations(data: TaskData, out: str | Path) -> Path:
    """The task's demonstrations, coloured by their attributes."""
    x = data.trajectories.numpy()
    if data.name == "toy2d":
        fig, ax = plt.subplots(figsize=(5.2, 5))
        names = data.attribute_values["passage"]
        cols = [COLORS[names.index(a["passage"])] for a in data.attributes]
        draw_toy2d(ax, x, data.meta["geometry"], cols)
        for k, n in enumerate(names):
            ax.plot([], [], color=COLORS[k], label=f"{n} passage")
        ax.legend(loc="upper right", fontsize=7)
        ax.set_title(f"toy2d: {data.n_demos} demonstrations (T = {data.horizon})")
        return _save(fig, out)
    if data.name == "pouring":
        return _plot_pouring_demos(data, out)
    from mmfp.tasks.waving import plot_waving

    plot_waving(x.astype(np.float64), data.attributes, out)
    return Path(out)


def _plot_pouring_demos(data: TaskData, out: str | Path) -> Path:
    from mmfp.core.geometry import so3_log_np

    x = data.trajectories.numpy().astype(np.float64)
    dirs = data.attribute_values["direction"]
    cols = [COLORS[dirs.index(a["direction"])] for a in data.attributes]
    ls = ["-" if a["style"] == "water" else "--" for a in data.attributes]
    fig = plt.figure(figsize=(14, 4.6))
    fig.subplots_adjust(wspace=0.35)
    ax = fig.add_subplot(1, 3, 1, projection="3d")
    draw_pouring(ax, x, cols, linestyles=ls)
    ax.set_title("bottle paths (solid water, dashed wine)")
    ax2 = fig.add_subplot(1, 3, 2)
    for i in range(len(x)):
        ax2.plot(x[i, :, 0, 3], x[i, :, 1, 3], color=cols[i], ls=ls[i])
        ax2.plot(x[i, -1, 0, 3], x[i, -1, 1, 3], "o", color=cols[i])
    ax2.set_aspect("equal")
    ax2.set_xlabel("x [m]")
    ax2.set_ylabel("y [m]")
    ax2.set_title("top view (dot: end of pour)")
    for k, d in enumerate(dirs):
        ax2.plot([], [], color=COLORS[k], label=d)
    ax2.legend(fontsize=7)
    ax3 = fig.add_subplot(1, 3, 3)
    R0 = x[:, :1, :3, :3]
    rel = np.swapaxes(R0, -1, -2) @ x[:, :, :3, :3]
    ang = np.linalg.norm(so3_log_np(rel), axis=-1)
    for i in range(len(x)):
        ax3.plot(np.degrees(ang[i]), color=cols[i], ls=ls[i])
    ax3.set_xlabel("time step")
    ax3.set_ylabel("rotation from start [deg]")
    ax3.set_title("rotation from the start pose")
    fig.suptitle(f"pouring: {data.n_demos} real demonstrations (T = {data.horizon})")
    return _save(fig, out)
