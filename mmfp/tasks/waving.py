"""Synthetic "waving" data set: a Franka Panda (7 arm joints) waves hello.

Conventions
-----------
* Robot base frame (Panda ``panda_link0``): +x points forward (away from the robot's front),
  +y to the **robot's own left**, +z up.  A person stands in front of the robot, facing it.
* Directions are named from the robot's point of view: ``"left"`` is the robot's left (+y),
  i.e. positive base yaw (joint 1).  Seen by the person in front, "left" is on the person's
  right.  Default base yaw per direction: very left +70 deg, left +35 deg, front 0,
  right -35 deg, very right -70 deg (``direction_yaw_deg`` in params.yaml), plus a small
  per-demo jitter (``yaw_jitter_deg``).
* Home pose: the Panda's standard "ready" pose ``[0, -0.785, 0, -2.356, 0, 1.571, 0.785]``
  (hand in front of the robot, pointing down).  Every trajectory rests there at the start
  and at the end (exactly zero velocity over the first and last few steps).

Each trajectory (T steps, radians) is::

    q(t) = home + s(t) * (raised - home) + e(t) * wave(t)

where ``s`` is a minimum-jerk raise (0 -> 1), a hold, and a minimum-jerk return (1 -> 0);
``e`` is a minimum-jerk envelope that fades the wave in after the raise and out before the
return; ``raised`` is the hand-up posture (joint 1 = the direction's yaw, other joints
jittered per demo) and ``wave(t)`` is a per-joint sinusoid (per-style joint amplitudes times
a per-demo scale, a per-demo frequency and phase, and for ``"very big"`` a shoulder/elbow
"bob" at twice the frequency so that the hand sweeps along an arc).  Styles differ in which
joints carry the wave: ``very big`` = upper arm roll + shoulder + elbow + base (large
sweeping waves), ``big`` = upper arm + forearm roll (medium), ``small`` = forearm roll with
the wrist (small, wrist-dominated).  All numbers live in the ``tasks.waving`` section of
``params.yaml``.
"""

from __future__ import annotations

import functools
import glob
import os
import site
import sys
from pathlib import Path
from typing import Any

import numpy as np

from mmfp.errors import DataValidationError, MMFPError
from mmfp.tasks.base import Task, TaskData
from mmfp.tasks.builtin import builtin_phrasebook, builtin_task_data, load_builtin_texts

DIRECTIONS = ("very left", "left", "front", "right", "very right")
STYLES = ("very big", "big", "small")

#: Panda "ready" pose; the documented default of ``tasks.waving.home_pose``.
HOME_POSE = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])

ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
_URDF_TAIL = ("share", "example-robot-data", "robots", "panda_description", "urdf", "panda.urdf")
_INSTALL_HINT = "install it with `pip install pin example-robot-data`"


# --------------------------------------------------------------------------------------
# Robot model
# --------------------------------------------------------------------------------------


def _candidate_prefixes() -> list[Path]:
    prefixes: list[Path] = []
    try:  # cmeel knows its own prefix
        import cmeel  # type: ignore

        pre = getattr(cmeel, "prefix", None)
        if pre is not None:
            prefixes.append(Path(pre() if callable(pre) else pre))
    except Exception:  # noqa: BLE001 - cmeel is optional, fall back to globbing
        pass
    dirs = list(sys.path)
    try:
        dirs += site.getsitepackages() + [site.getusersitepackages()]
    except Exception:  # noqa: BLE001
        pass
    for d in dirs:
        if d:
            prefixes.append(Path(d) / "cmeel.prefix")
    prefixes += [Path(sys.prefix), Path("/opt/openrobots"), Path("/usr/local"), Path("/usr")]
    return prefixes


@functools.lru_cache(maxsize=1)
def panda_urdf_path() -> Path:
    """Path of ``panda.urdf`` from the ``example-robot-data`` package (cmeel prefix).

    ``$MMFP_PANDA_URDF`` overrides the search.
    """
    env = os.environ.get("MMFP_PANDA_URDF")
    if env:
        p = Path(env)
        if not p.is_file():
            raise MMFPError(f"MMFP_PANDA_URDF={env} is not a file; unset it or point it at panda.urdf")
        return p
    for pre in _candidate_prefixes():
        p = pre.joinpath(*_URDF_TAIL)
        if p.is_file():
            return p
    for d in sys.path:  # last resort: any copy below a site-packages folder
        if d and os.path.isdir(d):
            hits = sorted(glob.glob(os.path.join(d, "**", "panda_description", "urdf", "panda.urdf"), recursive=True))
            if hits:
                return Path(hits[0])
    raise MMFPError(
        "Panda URDF not found (looked for cmeel.prefix/share/example-robot-data/robots/panda_description/"
        f"urdf/panda.urdf): the waving task needs the `example-robot-data` package; {_INSTALL_HINT}"
    )


@functools.lru_cache(maxsize=1)
def panda_model():
    """Pinocchio model of the 7 Panda arm joints (finger joints locked at their neutral value)."""
    try:
        import pinocchio as pin
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise MMFPError(f"the waving task needs Pinocchio (PyPI package `pin`); {_INSTALL_HINT}") from exc
    full = pin.buildModelFromUrdf(str(panda_urdf_path()))
    lock = [full.getJointId(n) for n in full.names[1:] if n not in ARM_JOINTS]
    model = pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full
    names = tuple(model.names[1:])
    if model.nq != 7 or names != ARM_JOINTS:
        raise MMFPError(f"unexpected Panda model: joints {names}, expected {ARM_JOINTS}")
    return model


def _ee_frame_id(model) -> int:
    for name in ("panda_hand", "panda_link8"):
        if model.existFrame(name):
            return model.getFrameId(name)
    raise MMFPError("Panda model has neither a 'panda_hand' nor a 'panda_link8' frame")


def joint_limits() -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper position limits (7,) of the arm joints, from the URDF."""
    m = panda_model()
    return np.array(m.lowerPositionLimit, dtype=float), np.array(m.upperPositionLimit, dtype=float)


def end_effector_positions(q: np.ndarray) -> np.ndarray:
    """Forward kinematics of the hand frame: q (..., 7) -> (..., 3) positions in the base frame."""
    import pinocchio as pin

    q = np.asarray(q, dtype=float)
    if q.shape[-1] != 7:
        raise ValueError(f"expected joint angles with last dimension 7, got shape {q.shape}")
    model = panda_model()
    data = model.createData()
    fid = _ee_frame_id(model)
    flat = q.reshape(-1, 7)
    out = np.empty((flat.shape[0], 3))
    for i, qi in enumerate(flat):
        pin.forwardKinematics(model, data, qi)
        out[i] = pin.updateFramePlacement(model, data, fid).translation
    return out.reshape(q.shape[:-1] + (3,))


def within_joint_limits(q: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """Per trajectory (q of shape (..., T, 7)): True where every step keeps ``margin`` rad from the limits."""
    lo, hi = joint_limits()
    q = np.asarray(q, dtype=float)
    ok = (q >= lo + margin) & (q <= hi - margin)
    return ok.all(axis=(-1, -2))


def joint_limit_violation(q: np.ndarray, margin: float = 0.0) -> str | None:
    """A message naming the first demo, step and joint out of limits (minus ``margin``), or None."""
    lo, hi = joint_limits()
    q = np.asarray(q, dtype=float)
    q3 = q.reshape((-1,) + q.shape[-2:])
    bad = ~((q3 >= lo + margin) & (q3 <= hi - margin))
    if not bad.any():
        return None
    demo, step, joint = (int(v) for v in np.argwhere(bad)[0])
    val = q3[demo, step, joint]
    return (
        f"demo {demo}, step {step}, joint {ARM_JOINTS[joint]}: {val:.4f} rad outside "
        f"[{lo[joint] + margin:.4f}, {hi[joint] - margin:.4f}] (limits with margin {margin})"
    )


# --------------------------------------------------------------------------------------
# Generation
# --------------------------------------------------------------------------------------


def _min_jerk(u: np.ndarray) -> np.ndarray:
    """0 -> 1 minimum-jerk blend for u in [0, 1] (clipped outside): zero velocity and acceleration at both ends."""
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10.0 - 15.0 * u + 6.0 * u**2)


def _ramp(t: np.ndarray, start: float, end: float) -> np.ndarray:
    return _min_jerk((t - start) / max(end - start, 1e-9))


def _uniform(rng: np.random.Generator, bounds) -> float:
    lo, hi = (float(b) for b in bounds)
    return float(rng.uniform(lo, hi))


def _get(cfg: dict[str, Any], key: str) -> Any:
    if key not in cfg:
        raise MMFPError(f"tasks.waving.{key} missing from params.yaml")
    return cfg[key]


def wave_window(cfg: dict[str, Any]) -> tuple[int, int]:
    """Step range [start, end) that is inside the steady wave of every demo (``wave_window`` fraction)."""
    T = int(_get(cfg, "T"))
    a, b = (float(v) for v in _get(cfg, "wave_window"))
    return int(round(a * (T - 1))), int(round(b * (T - 1))) + 1


def _one_demo(cfg: dict[str, Any], direction: str, style: str, rng: np.random.Generator) -> np.ndarray:
    T = int(_get(cfg, "T"))
    t = np.linspace(0.0, 1.0, T)
    home = np.asarray(_get(cfg, "home_pose"), dtype=float)
    raised = np.asarray(_get(cfg, "raised_pose"), dtype=float).copy()
    jitter = np.asarray(_get(cfg, "posture_jitter"), dtype=float)
    raised += rng.uniform(-1.0, 1.0, size=7) * jitter
    yaw = np.deg2rad(float(_get(cfg, "direction_yaw_deg")[direction]))
    raised[0] = yaw + np.deg2rad(float(_get(cfg, "yaw_jitter_deg"))) * rng.uniform(-1.0, 1.0)

    tim = _get(cfg, "timing")
    r0 = _uniform(rng, tim["raise_start"])
    r1 = r0 + _uniform(rng, tim["raise_duration"])
    b0 = _uniform(rng, tim["return_start"])
    b1 = b0 + _uniform(rng, tim["return_duration"])
    w0 = r1 - _uniform(rng, tim["wave_overlap"])  # the wave starts just before the hand is fully up
    w1 = w0 + _uniform(rng, tim["wave_ramp"])
    w3 = b0 + _uniform(rng, tim["wave_overlap"])  # ... and ends just after the return began
    w2 = w3 - _uniform(rng, tim["wave_ramp"])
    if not (0.0 < r0 < w0 < w1 < w2 < w3 and w1 <= float(cfg["wave_window"][0]) and w2 >= float(cfg["wave_window"][1])):
        raise DataValidationError(
            f"tasks.waving.timing gives an inconsistent schedule (raise {r0:.3f}-{r1:.3f}, wave {w0:.3f}-{w3:.3f}, "
            f"return {b0:.3f}-{b1:.3f}); the steady wave must cover wave_window {cfg['wave_window']}"
        )
    if b1 >= 1.0:
        raise DataValidationError(f"tasks.waving.timing: the return ends at {b1:.3f} >= 1 (end of the trajectory)")

    s = _ramp(t, r0, r1) - _ramp(t, b0, b1)  # raise, hold, return
    env = _ramp(t, w0, w1) - _ramp(t, w2, w3)

    st = _get(cfg, "styles")[style]
    scale = _uniform(rng, st["amplitude_scale"])
    amp = np.asarray(st["joint_amplitude"], dtype=float) * scale
    bob = np.asarray(st["bob_amplitude"], dtype=float) * scale
    lag = np.asarray(st["phase_lag"], dtype=float)
    freq = _uniform(rng, st["frequency_hz"]) * float(_get(cfg, "duration_s"))  # cycles per trajectory
    # the wave starts where the fade-in starts, in a similar phase (people begin a wave the same way)
    jitter = float(_get(cfg, "phase_jitter"))
    phase0 = rng.uniform(-jitter, jitter)
    theta = 2.0 * np.pi * freq * (t[:, None] - w0) + phase0 - lag[None, :]
    wave = amp[None, :] * np.sin(theta) + bob[None, :] * np.cos(2.0 * theta)

    return home[None, :] + s[:, None] * (raised - home)[None, :] + env[:, None] * wave


def generate_waving(cfg: dict[str, Any]) -> tuple[np.ndarray, list[dict[str, str]]]:
    """The waving demonstrations: (N, T, 7) joint angles (rad) and per demo {"direction", "style"}.

    N = 5 directions x 3 styles x ``n_per_setting``; demos ordered by direction, then style, then
    repeat.  Deterministic given ``cfg["seed"]``.  Raises DataValidationError if any demo leaves
    the joint limits (minus ``limit_margin``), naming demo, step and joint.
    """
    rng = np.random.default_rng(int(_get(cfg, "seed")))
    n_rep = int(_get(cfg, "n_per_setting"))
    home = np.asarray(_get(cfg, "home_pose"), dtype=float)
    if home.shape != (7,):
        raise MMFPError(f"tasks.waving.home_pose must have 7 entries, got {home.shape}")
    trajs: list[np.ndarray] = []
    attrs: list[dict[str, str]] = []
    for direction in DIRECTIONS:
        for style in STYLES:
            for _ in range(n_rep):
                trajs.append(_one_demo(cfg, direction, style, rng))
                attrs.append({"direction": direction, "style": style})
    q = np.stack(trajs).astype(np.float64)
    if not np.isfinite(q).all():
        raise DataValidationError("waving: generated trajectories contain non-finite values")
    msg = joint_limit_violation(q, margin=float(_get(cfg, "limit_margin")))
    if msg is not None:
        raise DataValidationError(f"waving: {msg}; adjust tasks.waving in params.yaml")
    return q, attrs


# --------------------------------------------------------------------------------------
# Features and plot
# --------------------------------------------------------------------------------------


def wave_features(trajectories: np.ndarray, window: tuple[int, int]) -> dict[str, np.ndarray]:
    """What a viewer sees during the steady wave (steps ``window``), per demo.

    Returns ``yaw_deg`` (mean hand bearing atan2(y, x) from the base), ``amplitude_m``
    (sqrt(2) x std of the hand's sideways offset, perpendicular to that bearing, i.e. the
    amplitude of a sinusoidal sweep) and ``height_m`` (mean hand height).
    """
    ee = end_effector_positions(np.asarray(trajectories)[:, window[0] : window[1]])
    yaw = np.arctan2(ee[..., 1], ee[..., 0])
    mean_yaw = np.arctan2(np.sin(yaw).mean(axis=1), np.cos(yaw).mean(axis=1))
    side = -ee[..., 0] * np.sin(mean_yaw)[:, None] + ee[..., 1] * np.cos(mean_yaw)[:, None]
    return {
        "yaw_deg": np.rad2deg(mean_yaw),
        "amplitude_m": np.sqrt(2.0) * side.std(axis=1),
        "height_m": ee[..., 2].mean(axis=1),
    }


def plot_waving(trajectories: np.ndarray, attributes: list[dict], out_path) -> None:
    """Hand paths by FK: top view (x-y) by direction, front views (y-z) by style, and joint angles."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    q = np.asarray(trajectories, dtype=float)
    ee = end_effector_positions(q)
    dir_col = dict(zip(DIRECTIONS, ["tab:purple", "tab:blue", "tab:green", "tab:olive", "tab:brown"]))
    sty_col = {"very big": "tab:red", "big": "tab:orange", "small": "tab:green"}

    fig = plt.figure(figsize=(17, 9.5))
    gs = fig.add_gridspec(2, 6)
    ax_top = fig.add_subplot(gs[0, 0:2])
    ax_joint = fig.add_subplot(gs[0, 2:6])
    ax_front = [fig.add_subplot(gs[1, 0])]
    ax_front += [fig.add_subplot(gs[1, i], sharex=ax_front[0], sharey=ax_front[0]) for i in range(1, 5)]
    ax_amp = fig.add_subplot(gs[1, 5])

    seen: set[str] = set()
    for x, a in zip(ee, attributes):
        d = a.get("direction")
        ax_top.plot(x[:, 1], x[:, 0], color=dir_col.get(d, "k"), lw=0.9, alpha=0.85, label=None if d in seen else d)
        seen.add(d)
    ax_top.plot(0, 0, "ks", ms=8, label="robot base")
    ax_top.plot(ee[0, 0, 1], ee[0, 0, 0], "k*", ms=12, label="home (hand)")
    ax_top.set_xlabel("y [m]  (+y = robot's left)")
    ax_top.set_ylabel("x [m]  (forward)")
    ax_top.invert_xaxis()  # looking down from above with +x up the page: robot's left is on the left
    ax_top.set_aspect("equal")
    ax_top.set_title("Top view of the hand paths, by direction")
    ax_top.legend(fontsize=8, loc="lower left")
    ax_top.grid(alpha=0.3)

    # Front view per direction, in the frame of the hand's mean bearing during the middle of the
    # demo (as seen by a person standing there): sideways offset vs height.  Bold: hand up
    # (above 90% of its raised height), faint: raise and return.
    T_ = q.shape[1]
    mid = slice(int(0.35 * T_), max(int(0.65 * T_), int(0.35 * T_) + 1))
    for k, d in enumerate(DIRECTIONS):
        ax = ax_front[k]
        seen_s: set[str] = set()
        for x, a in zip(ee, attributes):
            if a.get("direction") != d:
                continue
            bearing = np.arctan2(x[mid, 1], x[mid, 0])
            yaw = np.arctan2(np.sin(bearing).mean(), np.cos(bearing).mean())
            side = -x[:, 0] * np.sin(yaw) + x[:, 1] * np.cos(yaw)
            up = x[:, 2] >= x[0, 2] + 0.9 * (x[mid, 2].mean() - x[0, 2])
            s = a.get("style")
            col = sty_col.get(s, "k")
            ax.plot(side, x[:, 2], color=col, lw=0.6, alpha=0.25)
            ax.plot(np.where(up, side, np.nan), np.where(up, x[:, 2], np.nan), color=col, lw=1.1,
                    label=None if s in seen_s else s)
            seen_s.add(s)
        ax.set_title(f"Front view, '{d}'", fontsize=10)
        ax.set_xlabel("sideways [m] (+ = robot's left =\nviewer's right)", fontsize=8)
        if k == 0:
            ax.set_ylabel("height z [m]")
            ax.legend(fontsize=8, loc="lower left")
        # Not inverted: a person facing the robot sees the robot's left (+) on their right.
        ax.grid(alpha=0.3)

    # Joint angles of a few demos (first demo of each style, for the first direction shown).
    lo, hi = joint_limits()
    joint_cols = plt.get_cmap("tab10")(np.arange(7))
    picks: list[int] = []
    for s in STYLES:
        for i, a in enumerate(attributes):
            if a.get("style") == s and a.get("direction") == "left":
                picks.append(i)
                break
    picks = picks or list(range(min(3, len(q))))
    styles_ls = ["-", "--", ":"]
    t = np.arange(q.shape[1])
    for n, i in enumerate(picks):
        for j in range(7):
            ax_joint.plot(
                t, q[i, :, j], color=joint_cols[j], ls=styles_ls[n % 3], lw=1.0, label=f"joint {j + 1}" if n == 0 else None
            )
    for j in range(7):
        ax_joint.axhline(lo[j], color=joint_cols[j], lw=0.4, alpha=0.4)
        ax_joint.axhline(hi[j], color=joint_cols[j], lw=0.4, alpha=0.4)
    desc = ", ".join(f"{styles_ls[n % 3]} demo {i} ({attributes[i].get('direction')}, {attributes[i].get('style')})" for n, i in enumerate(picks))
    ax_joint.set_title(f"Joint angles over time: {desc}; thin lines = joint limits", fontsize=10)
    ax_joint.set_xlabel("step")
    ax_joint.set_ylabel("angle [rad]")
    ax_joint.legend(fontsize=8, ncol=7, loc="upper center")
    ax_joint.set_ylim(-3.3, 4.4)
    ax_joint.grid(alpha=0.3)

    # Feature scatter: mean hand bearing vs sideways amplitude during the middle of the demo.
    T = q.shape[1]
    feats = wave_features(q, (int(0.35 * T), int(0.65 * T)))
    for i, a in enumerate(attributes):
        ax_amp.scatter(feats["yaw_deg"][i], 100 * feats["amplitude_m"][i], color=sty_col.get(a.get("style"), "k"), s=18)
    ax_amp.set_xlabel("mean hand bearing [deg]")
    ax_amp.set_ylabel("wave amplitude [cm]")
    ax_amp.set_title("Bearing vs amplitude, by style\n(middle 30% of each demo)", fontsize=10)
    ax_amp.grid(alpha=0.3)

    fig.suptitle(f"Waving data set: {len(q)} Panda demos, T = {T}", fontsize=13)
    fig.tight_layout()
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)


# --------------------------------------------------------------------------------------
# The task
# --------------------------------------------------------------------------------------


class WavingTask(Task):
    """7-DoF Franka Panda waving: direction and style (Table III of the paper)."""

    name = "waving"
    space = "R7"
    attribute_names = ("direction", "style")

    def text_sets(self):
        return load_builtin_texts(self.name)

    def phrasebook_path(self):
        return builtin_phrasebook(self.name)

    def build(self) -> TaskData:
        cfg = self.config()
        x, attributes = generate_waving(cfg)
        return builtin_task_data(self, x, attributes, {"direction": list(DIRECTIONS), "style": list(STYLES)},
                                 int(cfg["T"]), (7,))

    def valid_motions(self, data: TaskData, x) -> np.ndarray:
        """Every step within the Panda's joint limits."""
        return within_joint_limits(x.numpy())

    def new_axis(self, fig, rows: int, cols: int, k: int):
        return fig.add_subplot(rows, cols, k)

    def draw(self, ax, x: np.ndarray, color, alpha: float = 0.5, lw: float = 0.8) -> None:
        """The hand's path (forward kinematics) seen from the front: y (robot's left) against height."""
        p = end_effector_positions(np.asarray(x, dtype=np.float64))
        for traj in p:
            ax.plot(traj[:, 1], traj[:, 2], color=color, alpha=alpha, lw=lw)
        ax.set_xlabel("y [m] (robot's left)")
        ax.set_ylabel("z [m]")
        ax.set_aspect("equal")

    def plot_demonstrations(self, data: TaskData, out):
        from pathlib import Path

        plot_waving(data.trajectories.numpy().astype(np.float64), data.attributes, out)
        return Path(out)
