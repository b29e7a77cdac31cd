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
