"""Matplotlib helpers shared by every task's pictures (Agg backend): colours, saving, generic drawing."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

if TYPE_CHECKING:  # pragma: no cover
    from mmfp.tasks.base import TaskData

COLORS = plt.get_cmap("tab10").colors


def save_figure(fig: plt.Figure, out: str | Path) -> Path:
    """Write ``fig`` to ``out`` (parents created) and close it."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return out


def draw_se3_positions(ax3d, poses: np.ndarray, colors=None, frames_every: int = 60, alpha: float = 0.9,
                       linestyles=None, lw: float = 1.3) -> None:
    """Paths of the frame origins of poses (N, T, 4, 4) in 3D, with the frame's z axis every ``frames_every``
    steps."""
    for i, x in enumerate(poses):
        p = x[:, :3, 3]
        col = None if colors is None else colors[i]
        ls = "-" if linestyles is None else linestyles[i]
        (line,) = ax3d.plot(p[:, 0], p[:, 1], p[:, 2], color=col, alpha=alpha, ls=ls, lw=lw)
        for t in range(0, len(x), frames_every):
            axis = x[t, :3, 2] * 0.05
            ax3d.plot(*[np.array([p[t, k], p[t, k] + axis[k]]) for k in range(3)], color=line.get_color(), lw=0.8)
    ax3d.set_xlabel("x")
    ax3d.set_ylabel("y")
    ax3d.set_zlabel("z")


def draw_generic(ax, x: np.ndarray, space: str, color, alpha: float = 0.5, lw: float = 0.8) -> None:
    """Any task's trajectories x (n, T, *Q) in one colour: SE(3) and R^3 as 3D paths, R^2 as planar
    paths, higher R^n as every coordinate over time."""
    x = np.asarray(x)
    if space == "SE3":
        draw_se3_positions(ax, x, [color] * len(x), frames_every=10**9, alpha=alpha, lw=lw)
        return
    d = x.shape[-1]
    for traj in x:
        if d == 2:
            ax.plot(traj[:, 0], traj[:, 1], color=color, alpha=alpha, lw=lw)
        elif d == 3:
            ax.plot(traj[:, 0], traj[:, 1], traj[:, 2], color=color, alpha=alpha, lw=lw)
        else:
            ax.plot(traj, color=color, alpha=alpha, lw=lw)
    if d > 3:
        ax.set_xlabel("time step")
        ax.set_ylabel("coordinates")


def plot_demos_by_attribute(data: "TaskData", out: str | Path) -> Path:
    """One panel per attribute: the demonstrations drawn by their task, coloured by that attribute's value."""
    task = data.task
    attrs = list(data.attribute_values)
    fig = plt.figure(figsize=(5.0 * max(1, len(attrs)), 4.6))
    x = data.trajectories.numpy()
    for k, attr in enumerate(attrs or [None]):
        ax = task.new_axis(fig, 1, max(1, len(attrs)), k + 1)
        values = data.attribute_values.get(attr, [None]) if attr else [None]
        for j, v in enumerate(values):
            idx = [i for i, a in enumerate(data.attributes) if attr is None or a[attr] == v]
            if idx:
                task.draw(ax, x[idx], COLORS[j % len(COLORS)], alpha=0.85, lw=1.1)
                ax.plot([], [], color=COLORS[j % len(COLORS)], label=str(v))
        if attr:
            ax.legend(fontsize=7)
            ax.set_title(f"by {attr}")
    fig.suptitle(f"{data.name}: {data.n_demos} demonstrations (T = {data.horizon}, {data.space})")
    return save_figure(fig, out)
