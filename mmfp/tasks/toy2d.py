"""2D navigation: from one start to the origin through one of four passages.

Four round obstacles sit at (+-c, +-c) in [-1, 1]^2; the gaps between them along the axes are the
"upper", "lower", "left" and "right" passages. Each demonstration follows a route of waypoints
(jittered), interpolated by a cubic spline in arc length and timed by a warped minimum-jerk profile,
so that the five demonstrations per passage differ in lane, corner cutting and speed profile.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from mmfp.errors import DataValidationError
from mmfp.tasks.base import Task, TaskData
from mmfp.tasks.builtin import builtin_phrasebook, builtin_task_data, load_builtin_texts

PASSAGES = ("upper", "lower", "left", "right")
PASSAGE_ANGLES = {"right": 0.0, "upper": np.pi / 2, "left": np.pi, "lower": -np.pi / 2}


@dataclass(frozen=True)
class Toy2DGeometry:
    """Start, goal and obstacles of the 2D task, read from ``tasks.toy2d`` in params.yaml."""

    start: np.ndarray  # (2,)
    goal: np.ndarray  # (2,)
    centers: np.ndarray  # (4, 2)
    radius: float
    start_tolerance: float
    goal_tolerance: float
    passage_radius: float

    @classmethod
    def from_params(cls, cfg: dict) -> "Toy2DGeometry":
        c = float(cfg["obstacle_center"])
        centers = np.array([[c, c], [-c, c], [-c, -c], [c, -c]], dtype=float)
        return cls(
            start=np.asarray(cfg["start"], dtype=float),
            goal=np.asarray(cfg["goal"], dtype=float),
            centers=centers,
            radius=float(cfg["obstacle_radius"]),
            start_tolerance=float(cfg["start_tolerance"]),
            goal_tolerance=float(cfg["goal_tolerance"]),
            passage_radius=float(cfg["passage_radius"]),
        )

    def obstacle_distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distance to the nearest obstacle boundary. points (..., 2) -> (...); < 0 inside."""
        d = np.linalg.norm(points[..., None, :] - self.centers, axis=-1)  # (..., 4)
        return d.min(axis=-1) - self.radius

    def is_valid_path(self, path: np.ndarray) -> np.ndarray:
        """Path validity: starts at start, ends at goal, never inside an obstacle, stays in [-1, 1]^2.

        path (..., T, 2) -> bool (...).
        """
        path = np.asarray(path, dtype=float)
        starts = np.linalg.norm(path[..., 0, :] - self.start, axis=-1) <= self.start_tolerance
        ends = np.linalg.norm(path[..., -1, :] - self.goal, axis=-1) <= self.goal_tolerance
        free = (self.obstacle_distance(path) >= 0).all(axis=-1)
        inside = (np.abs(path) <= 1.0).all(axis=(-1, -2))
        return starts & ends & free & inside

    def passage_of(self, path: np.ndarray) -> np.ndarray:
        """Which passage a path took: the direction of its last inward crossing of the circle of
        radius ``passage_radius`` around the goal (inside it, the obstacles leave only the four gaps).

        path (..., T, 2) -> array of passage names (...); "none" if it never enters the circle.
        """
        path = np.asarray(path, dtype=float)
        flat = path.reshape(-1, path.shape[-2], 2)
        out = []
        for p in flat:
            r = np.linalg.norm(p - self.goal, axis=-1)
            outside = r > self.passage_radius
            crossings = np.nonzero(outside[:-1] & ~outside[1:])[0]
            if len(crossings) == 0:
                out.append("none" if outside.all() or r[0] > self.passage_radius else _nearest_passage(p[-1] - self.goal))
                continue
            k = crossings[-1] + 1
            out.append(_nearest_passage(p[k] - self.goal))
        return np.array(out, dtype=object).reshape(path.shape[:-2])


def _nearest_passage(v: np.ndarray) -> str:
    ang = np.arctan2(v[1], v[0])
    diffs = {name: abs(np.angle(np.exp(1j * (ang - a)))) for name, a in PASSAGE_ANGLES.items()}
    return min(diffs, key=diffs.get)


def _route(passage: str, geo: Toy2DGeometry, rng: np.random.Generator, cfg: dict) -> np.ndarray:
    """Waypoints (K, 2) from the start to the goal through ``passage``.

    Routes are drawn for "left" and "upper" and mirrored across the diagonal (x <-> y) for "lower"
    and "right", since the start lies on the diagonal.
    """
    c, r = float(cfg["obstacle_center"]), geo.radius
    outer = c + r  # outer edge of the obstacles
    lane_out = 0.5 * (outer + 1.0)  # middle of the corridor between the obstacles and the border
    j = float(cfg["waypoint_jitter"])
    lane = rng.uniform(-1, 1) * float(cfg["lane_jitter"])  # lateral offset inside the passage
    entry = outer - rng.uniform(0.0, 0.1)  # where the approach turns into the passage
    mid = 0.5 * c
    s = geo.start

    def jit() -> np.ndarray:
        return rng.uniform(-j, j, size=2)

    if passage in ("left", "lower"):
        pts = [s, np.array([-lane_out, -c]) + jit(), np.array([-entry, lane]), np.array([-mid, 0.5 * lane])]
    elif passage in ("upper", "right"):
        pts = [
            s,
            np.array([-lane_out, -c]) + jit(),
            np.array([-lane_out, c]) + jit(),
            np.array([-c, lane_out]) + jit(),
            np.array([lane, entry]),
            np.array([0.5 * lane, mid]),
        ]
    else:
        raise ValueError(passage)
    pts.append(geo.goal)
    way = np.stack(pts)
    if passage in ("lower", "right"):
        way = way[:, ::-1].copy()
    return way


def _spline_path(waypoints: np.ndarray, T: int, timing_jitter: float, rng: np.random.Generator) -> np.ndarray:
    """Cubic spline through waypoints (chord-length knots), sampled at T warped minimum-jerk times."""
    seg = np.linalg.norm(np.diff(waypoints, axis=0), axis=1)
    knots = np.concatenate([[0.0], np.cumsum(seg)])
    spline = CubicSpline(knots, waypoints, axis=0, bc_type="natural")
    dense_u = np.linspace(0, knots[-1], 4000)
    dense = spline(dense_u)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(dense, axis=0), axis=1))])
    t = np.linspace(0, 1, T)
    # warp: a random monotone bend of time, then minimum-jerk (zero velocity and acceleration at ends)
    w = rng.uniform(-timing_jitter, timing_jitter)
    tw = t + w * np.sin(np.pi * t) / np.pi
    tau = 10 * tw**3 - 15 * tw**4 + 6 * tw**5
    s = tau * arc[-1]
    u = np.interp(s, arc, dense_u)
    return spline(u)


def generate_toy2d(cfg: dict) -> tuple[np.ndarray, list[dict[str, str]], Toy2DGeometry]:
    """The 2D demonstrations: (4 * n_per_passage, T, 2), their passages, and the geometry.

    Deterministic given ``cfg["seed"]``; every demo is collision-free with ``clearance``.
    """
    geo = Toy2DGeometry.from_params(cfg)
    rng = np.random.default_rng(int(cfg["seed"]))
    T, n = int(cfg["T"]), int(cfg["n_per_passage"])
    clearance = float(cfg["clearance"])
    trajs, attrs = [], []
    for passage in PASSAGES:
        for _ in range(n):
            for _attempt in range(200):
                path = _spline_path(_route(passage, geo, rng, cfg), T, float(cfg["timing_jitter"]), rng)
                ok = geo.obstacle_distance(path).min() >= clearance and geo.is_valid_path(path)
                if ok and geo.passage_of(path) == passage:
                    break
            else:
                raise DataValidationError(
                    f"toy2d: could not draw a collision-free {passage} demo; lower tasks.toy2d.waypoint_jitter"
                )
            trajs.append(path)
            attrs.append({"passage": passage})
    return np.stack(trajs), attrs, geo


# --------------------------------------------------------------------------------------
# The task: data, geometric scorer, pictures
# --------------------------------------------------------------------------------------


def draw_toy2d(ax, paths: np.ndarray, geometry: Toy2DGeometry, colors=None, alpha: float = 0.9,
               lw: float = 1.4) -> None:
    """Paths (N, T, 2) over the obstacles, start and goal."""
    import matplotlib.pyplot as plt

    for c in geometry.centers:
        ax.add_patch(plt.Circle(c, geometry.radius, color="0.6", zorder=0))
    for i, p in enumerate(paths):
        ax.plot(p[:, 0], p[:, 1], color=None if colors is None else colors[i], alpha=alpha, lw=lw)
    ax.plot(*geometry.start, "ks", ms=7, label="start")
    ax.plot(*geometry.goal, "k*", ms=11, label="goal")
    ax.set_xlim(-1, 1)
    ax.set_ylim(-1, 1)
    ax.set_aspect("equal")


class GeometricScorer:
    """toy2d accuracy decided geometrically: ``path`` (valid: start, goal, no collision, in bounds) for
    every sample, ``passage`` (the passage it takes) for texts that name one."""

    classifier_accuracy: dict[str, float] = {}

    def __init__(self, geometry: Toy2DGeometry) -> None:
        self.geometry = geometry

    def correct(self, x, attributes: dict[str, str]) -> dict[str, np.ndarray]:
        xn = x.numpy()
        out = {"path": self.geometry.is_valid_path(xn)}
        if "passage" in attributes:
            out["passage"] = self.geometry.passage_of(xn) == attributes["passage"]
        return out


class Toy2DTask(Task):
    """2D navigation through one of four passages (Table I of the paper)."""

    name = "toy2d"
    space = "R2"
    attribute_names = ("passage",)

    def geometry(self) -> Toy2DGeometry:
        return Toy2DGeometry.from_params(self.config())

    def text_sets(self):
        return load_builtin_texts(self.name)

    def phrasebook_path(self):
        return builtin_phrasebook(self.name)

    def build(self) -> TaskData:
        cfg = self.config()
        x, attributes, geometry = generate_toy2d(cfg)
        return builtin_task_data(self, x, attributes, {"passage": list(PASSAGES)}, int(cfg["T"]), (2,),
                                 meta={"geometry": geometry})

    def accuracy_columns(self) -> list[str]:
        return ["path", "passage"]

    def valid_motions(self, data: TaskData, x) -> np.ndarray:
        return data.meta["geometry"].is_valid_path(x.numpy())

    @property
    def uses_classifier(self) -> bool:
        return False

    def scorer(self, data: TaskData) -> GeometricScorer:
        return GeometricScorer(data.meta["geometry"])

    def new_axis(self, fig, rows: int, cols: int, k: int):
        return fig.add_subplot(rows, cols, k)

    def draw(self, ax, x: np.ndarray, color, alpha: float = 0.5, lw: float = 0.8) -> None:
        draw_toy2d(ax, x, self.geometry(), [color] * len(x), alpha=alpha, lw=lw)

    def plot_demonstrations(self, data: TaskData, out):
        import matplotlib.pyplot as plt

        from mmfp.core.plotting import COLORS, save_figure

        fig, ax = plt.subplots(figsize=(5.2, 5))
        names = data.attribute_values["passage"]
        cols = [COLORS[names.index(a["passage"])] for a in data.attributes]
        draw_toy2d(ax, data.trajectories.numpy(), data.meta["geometry"], cols)
        for k, n in enumerate(names):
            ax.plot([], [], color=COLORS[k], label=f"{n} passage")
        ax.legend(loc="upper right", fontsize=7)
        ax.set_title(f"toy2d: {data.n_demos} demonstrations (T = {data.horizon})")
        return save_figure(fig, out)
