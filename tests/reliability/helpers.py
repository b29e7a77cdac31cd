"""Helpers shared by the reliability tests: run the CLI in-process, and the one-line error rule."""

from __future__ import annotations

from mmfp.cli import main


def run_cli(capsys, *argv):
    """(exit code, stdout, stderr) of ``mmfp ARGV`` run in this process."""
    rc = main([str(a) for a in argv])
    out = capsys.readouterr()
    return rc, out.out, out.err


def assert_one_line_error(rc, err, *needles):
    """rc 2, exactly one ``mmfp: error:`` line containing every needle, no traceback; returns the line."""
    assert rc == 2, err
    lines = [ln for ln in err.strip().splitlines() if ln.startswith("mmfp: error:")]
    assert len(lines) == 1 and "Traceback" not in err, err
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


def tiny_toy2d_mmfp(tmp, steps: int = 2) -> dict:
    """A tiny trained toy2d MMFP (``steps`` steps) and its manifold, saved under ``tmp`` with params of their own:
    {"tmp", "params_file", "params", "data", "encoder", "model" (the trained module), "checkpoint", "manifold"}.
    Call it inside a MonkeyPatch context that unsets MLFLOW_TRACKING_URI."""
    from conftest import tiny_params_file

    from mmfp import tasks
    from mmfp.config import load_params
    from mmfp.pipeline.runner import fit_manifold, fit_method
    from mmfp.text.encoder import TextEncoder

    params_file = tiny_params_file(tmp, steps=steps)
    params = load_params(params_file)
    data = tasks.load("toy2d", params)
    encoder = TextEncoder.from_params(params)
    manifold = fit_manifold(params, data, 0, progress=False)
    manifold.meta = {"task": "toy2d", "seed": 0, "method": "manifold"}
    model = fit_method(params, "mmfp", data, encoder, 0, manifold, progress=False)
    model.meta = {"task": "toy2d", "seed": 0, "method": "mmfp"}
    return {"tmp": tmp, "params_file": params_file, "params": params, "data": data, "encoder": encoder,
            "model": model, "checkpoint": model.save(tmp / "mmfp.pt"), "manifold": manifold.save(tmp / "manifold.pt")}
