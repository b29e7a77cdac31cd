"""Figures of trained models: samples per text, latent codes and text embeddings, latent samples,
and the flow's evolution from noise to trajectories."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from mmfp.core.plotting import COLORS, save_figure  # noqa: E402
from mmfp.tasks.base import TaskData  # noqa: E402

# one colour per method or flow time: tab10 without its grey (index 7), since obstacles are grey and demos black
METHOD_COLORS = tuple(c for i, c in enumerate(COLORS) if i != 7)


def _wrap(text: str, width: int = 34) -> str:
    import textwrap

    return "\n".join(textwrap.wrap(text, width))


def draw_trajectories(ax, data: TaskData, x: np.ndarray, color, alpha: float = 0.5, lw: float = 0.8) -> None:
    """Draw trajectories (n, T, *Q) of a task on an axis made by ``data.task.new_axis``."""
    data.task.draw(ax, x, color, alpha=alpha, lw=lw)


def _new_axis(fig, rows: int, cols: int, k: int, data: TaskData):
    return data.task.new_axis(fig, rows, cols, k)


def plot_samples(data: TaskData, texts: Sequence[str], samples: torch.Tensor, out: str | Path, n_show: int = 20,
                 title: str = "") -> Path:
    """Generated samples (len(texts), n, T, *Q) in blue, beside the demos annotated with each text (black)."""
    k = len(texts)
    cols = min(k, 4)
    rows = int(np.ceil(k / cols))
    # constrained layout keeps a long, wrapped text title clear of the figure title above it
    fig = plt.figure(figsize=(4.2 * cols, 4.0 * rows), layout="constrained")
    for i, text in enumerate(texts):
        ax = _new_axis(fig, rows, cols, i + 1, data)
        try:
            demos = data.demos_matching(data.text_spec(text).attributes)
        except KeyError:
            demos = []
        if demos:
            draw_trajectories(ax, data, data.trajectories[demos].numpy(), "k", alpha=0.8, lw=1.2)
        draw_trajectories(ax, data, samples[i, :n_show].numpy(), COLORS[0], alpha=0.45)
        ax.set_title(_wrap(text), fontsize=8)
    fig.suptitle(title or f"{data.name}: samples (blue) and the demos of each text (black)")
    return save_figure(fig, out)


def plot_latent_codes(z: torch.Tensor, data: TaskData, out: str | Path, tau: torch.Tensor | None = None,
                      texts: Sequence[str] | None = None) -> Path:
    """Demos' latent codes coloured by attributes (first 3 dims), and optionally the text embeddings tau."""
    z = z.detach().numpy()
    attrs = list(data.attribute_values)
    n_panels = len(attrs) + (1 if tau is not None else 0)
    fig = plt.figure(figsize=(4.6 * n_panels, 4.4))
    for k, attr in enumerate(attrs):
        ax = fig.add_subplot(1, n_panels, k + 1, projection="3d" if z.shape[1] >= 3 else None)
        values = data.attribute_values[attr]
        for j, v in enumerate(values):
            idx = [i for i, a in enumerate(data.attributes) if a[attr] == v]
            pts = z[idx]
            if z.shape[1] >= 3:
                ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], color=COLORS[j], label=v, s=30)
            else:
                ax.scatter(pts[:, 0], pts[:, 1] if z.shape[1] > 1 else np.zeros(len(pts)), color=COLORS[j], label=v)
        ax.set_title(f"latent codes g(x) by {attr}")
        ax.legend(fontsize=7)
    if tau is not None and texts is not None:
        tau = tau.detach().numpy()
        ax = fig.add_subplot(1, n_panels, n_panels, projection="3d" if tau.shape[1] >= 3 else None)
        primary = data.task.primary_attribute
        values = data.attribute_values.get(primary, []) if primary else []
        for i, t in enumerate(texts):
            spec = data.text_spec(t)
            v = spec.attributes.get(primary) if primary else None
            color = COLORS[values.index(v) % len(COLORS)] if v else "k"
            marker = {1: "o", 2: "^", 3: "s"}.get(spec.level, "D")
            coords = tau[i, :3] if tau.shape[1] >= 3 else np.pad(tau[i], (0, 2))[:2]
            ax.scatter(*coords, color=color, marker=marker, s=35)
        ax.set_title(f"text embeddings h(c): colour = {primary}\n(black: unnamed), o/^/s = level 1/2/3", fontsize=9)
    return save_figure(fig, out)


def plot_latent_samples(model, data: TaskData, texts: Sequence[str], out: str | Path, n: int = 300,
                        seed: int = 0) -> Path:
    """Latent samples of the flow for a few texts (e.g. one of each level), over the demos' codes."""
    g = torch.Generator().manual_seed(seed)
    zs = model.sample_latent(list(texts), n, g).numpy()
    codes = model.encode(data.trajectories).detach().numpy()
    fig = plt.figure(figsize=(4.6 * len(texts), 4.4))
    for i, t in enumerate(texts):
        ax = fig.add_subplot(1, len(texts), i + 1, projection="3d")
        ax.scatter(*zs[i, :, :3].T, s=4, alpha=0.3, color=COLORS[0], label="samples")
        match = data.demos_matching(data.text_spec(t).attributes)
        ax.scatter(*codes[:, :3].T, s=18, color="0.7", label="all demos")
        ax.scatter(*codes[match, :3].T, s=30, color="r", label="demos of this text")
        ax.set_title(_wrap(f"level {data.text_spec(t).level}: {t}"), fontsize=8)
        ax.legend(fontsize=7)
    return save_figure(fig, out)


def plot_flow_evolution(model, data: TaskData, text: str, out: str | Path, n: int = 40, seed: int = 0,
                        snapshots: Sequence[float] = (0.0, 0.25, 0.5, 0.75, 1.0)) -> Path:
    """Decoded trajectories along the latent ODE, from noise (s = 0) to samples (s = 1)."""
    g = torch.Generator().manual_seed(seed)
    path = model.sample_latent([text], n, g, return_path=True)  # (steps + 1, 1, n, m)
    steps = path.shape[0] - 1
    fig = plt.figure(figsize=(3.6 * len(snapshots), 3.6))
    for k, s in enumerate(snapshots):
        z = path[int(round(s * steps)), 0]
        x = model.decode(z).detach().numpy()
        ax = _new_axis(fig, 1, len(snapshots), k + 1, data)
        draw_trajectories(ax, data, x, METHOD_COLORS[k % len(METHOD_COLORS)], alpha=0.5)
        ax.set_title(f"s = {s:.2f}")
    fig.suptitle(_wrap(f"flow evolution for: {text}", 120))
    return save_figure(fig, out)


def representative_texts(data: TaskData) -> list[str]:
    """One text of each level (the first of each)."""
    out = []
    for level in sorted({s.level for s in data.texts}):
        out.append(data.texts_of_level(level)[0].text)
    return out


def training_figures(model, data: TaskData, out_dir: Path) -> list[Path]:
    """The figures logged after training a method (latent figures only for manifold methods)."""
    out_dir = Path(out_dir)
    texts = data.task.figure_texts(data)
    g = torch.Generator().manual_seed(0)
    paths = [plot_samples(data, texts, model.sample(texts, 20, g), out_dir / "samples.png",
                          title=f"{model.name} on {data.name}: samples (blue) vs demos (black)")]
    if hasattr(model, "sample_latent"):
        all_texts = [s.text for s in data.texts]
        with torch.no_grad():
            codes = model.encode(data.trajectories)
            tau = model.text_embedding(all_texts)
        paths.append(plot_latent_codes(codes, data, out_dir / "latent_and_text.png", tau, all_texts))
        paths.append(plot_latent_samples(model, data, representative_texts(data), out_dir / "latent_samples.png"))
        paths.append(plot_flow_evolution(model, data, representative_texts(data)[0], out_dir / "flow_evolution.png"))
    return paths


def comparison_texts(data: TaskData) -> list[str]:
    """The texts of the comparison figure: one per level, the deepest level twice."""
    texts = representative_texts(data)
    deepest = data.texts_of_level(max(s.level for s in data.texts))
    if len(deepest) > 1:
        texts.append(deepest[len(deepest) // 2].text)
    return texts


def plot_comparison(data: TaskData, models: dict[str, Any], out: str | Path, n: int = 20, seed: int = 0,
                    order: Sequence[str] = ()) -> Path:
    """Samples of every method (rows, in ``order`` first) for the same texts (columns), demos of each text in black."""
    from mmfp.reporting.paper import DISPLAY_NAMES

    texts = comparison_texts(data)
    order = [m for m in order if m in models] + sorted(set(models) - set(order))
    height = 3.4 * len(order) + 0.6
    fig = plt.figure(figsize=(3.8 * len(texts), height))
    fig.subplots_adjust(top=1 - 0.8 / height, bottom=0.3 / height, hspace=0.25)  # no empty band under the title
    for r, name in enumerate(order):
        x = models[name].sample(texts, n, torch.Generator().manual_seed(seed))
        for c, text in enumerate(texts):
            ax = _new_axis(fig, len(order), len(texts), r * len(texts) + c + 1, data)
            demos = data.demos_matching(data.text_spec(text).attributes)
            draw_trajectories(ax, data, data.trajectories[demos].numpy(), "k", alpha=0.8, lw=1.2)
            draw_trajectories(ax, data, x[c].numpy(), METHOD_COLORS[r % len(METHOD_COLORS)], alpha=0.45)
            if r == 0:
                ax.set_title(_wrap(text), fontsize=8)
            if c == 0:
                label = DISPLAY_NAMES.get(name, name)
                if hasattr(ax, "text2D"):  # 3D axes: a y label would sit on the z axis
                    ax.text2D(-0.1, 0.5, label, transform=ax.transAxes, rotation=90, va="center", fontsize=11)
                else:
                    ax.set_ylabel(label, fontsize=11)
    fig.suptitle(f"{data.name}: samples of every method (colour) and the demos of each text (black)", y=1 - 0.2 / height)
    return save_figure(fig, out)
