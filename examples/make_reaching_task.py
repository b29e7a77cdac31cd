"""Write an example of your own task in the import format: 3D reaching with two attributes.

    python examples/make_reaching_task.py --out my_task      # -> my_task/demos.npz, my_task/texts.json
    mmfp task import reaching --demos my_task/demos.npz --texts my_task/texts.json

A hand moves from a start point to one of two targets ("left" / "right") with an arc that bulges "up" or
"down" on the way; 4 demonstrations per combination, T = 60 steps, R^3. Replace the arrays and texts with
your own recordings: ``trajectories`` (N, T, D) for R^D or (N, T, 4, 4) poses for SE(3).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

TARGETS = {"left": np.array([0.4, 0.3, 0.2]), "right": np.array([0.4, -0.3, 0.2])}
ARCS = {"up": 1.0, "down": -1.0}


def make_demos(n_per: int = 4, T: int = 60, seed: int = 0) -> tuple[np.ndarray, list[dict[str, str]]]:
    rng = np.random.default_rng(seed)
    start = np.array([0.0, 0.0, 0.2])
    s = np.linspace(0.0, 1.0, T)[:, None]
    ease = 3 * s**2 - 2 * s**3
    trajs, demos = [], []
    for side, target in TARGETS.items():
        for arc, sign in ARCS.items():
            for _ in range(n_per):
                goal = target + rng.normal(0.0, 0.01, 3)
                height = sign * rng.uniform(0.12, 0.18)
                path = start + ease * (goal - start)
                path[:, 2:] += height * np.sin(np.pi * ease)
                trajs.append(path + rng.normal(0.0, 0.002, path.shape))
                demos.append({"side": side, "arc": arc})
    return np.stack(trajs), demos


def texts() -> list[dict]:
    out = [{"text": "Reach for the target.",
            "paraphrases_train": ["Move your hand to the target.", "Go and reach the target.", "Reach out to the goal."],
            "paraphrases_heldout": ["Put your hand on the goal point."]}]
    for side in TARGETS:
        out.append({"text": f"Reach to the {side}.", "side": side,
                    "paraphrases_train": [f"Move to the {side} target.", f"Reach the target on the {side}.",
                                          f"Go {side}."],
                    "paraphrases_heldout": [f"Put your hand on the {side} one."]})
    for arc in ARCS:
        out.append({"text": f"Reach with an arc going {arc}.", "arc": arc,
                    "paraphrases_train": [f"Reach while arcing {arc}.", f"Move in an {arc}ward curve.",
                                          f"Take a path that bends {arc}."],
                    "paraphrases_heldout": [f"Curve {arc} on the way to the target."]})
    for side in TARGETS:
        for arc in ARCS:
            out.append({"text": f"Reach to the {side} with an arc going {arc}.", "side": side, "arc": arc,
                        "paraphrases_train": [f"Go {side}, arcing {arc}.", f"Reach the {side} target along an {arc}ward curve.",
                                              f"Move to the {side} target with the path bending {arc}."],
                        "paraphrases_heldout": [f"Curve {arc} while reaching {side}."]})
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="folder for demos.npz and texts.json")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    x, demos = make_demos()
    np.savez_compressed(out / "demos.npz", trajectories=x)
    spec = {"attributes": {"side": list(TARGETS), "arc": list(ARCS)}, "demos": demos, "texts": texts()}
    (out / "texts.json").write_text(json.dumps(spec, indent=1))
    print(f"wrote {out / 'demos.npz'} {x.shape} and {out / 'texts.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
