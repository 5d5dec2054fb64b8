"""Helpers shared by the CLI tests of every package (imported as ``from clitools import ...``)."""

from __future__ import annotations

from pathlib import Path

from rigtools.cli import main


def run_cli(argv, capsys):
    """(exit status, stdout, stderr) of ``anyview ARGV`` run in-process."""
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse usage errors
        rc = exc.code
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def assert_one_line_error(rc, err, *names):
    """Exit status 2, exactly one line on stderr, no traceback, the line names every item of ``names``."""
    assert rc == 2, f"exit status {rc}, stderr:\n{err}"
    assert "Traceback" not in err, err
    lines = err.splitlines()
    assert len(lines) == 1, f"expected exactly one line on stderr, got {len(lines)}:\n{err}"
    for name in names:
        assert str(name) in lines[0], f"{name!r} not named in: {lines[0]}"
    return lines[0]


def run_cli_anyview_lines(argv, capsys):
    """(exit status, stdout, the stderr lines that start with 'anyview') of ``anyview ARGV``:
    the tool's own messages without progress bars and library warnings."""
    rc, out, err = run_cli(argv, capsys)
    return rc, out, [line for line in err.strip().splitlines() if line.startswith("anyview")]


def realdata_root():
    """``$ANYVIEW_REALDATA``, else the project's ``../shared/realdata`` (from the clone or from one
    folder further up), else None: real calibration data that tests use when it is there."""
    import os

    here = Path(__file__).resolve().parents[1]
    env = os.environ.get("ANYVIEW_REALDATA")
    for cand in ([Path(env)] if env else []) + [here.parent / "shared" / "realdata",
                                                here.parent.parent / "shared" / "realdata"]:
        if cand.is_dir():
            return cand.resolve()
    return None


def plotly_traces(page: str) -> list[dict]:
    """The traces of the (first) plotly figure in an HTML page, as plotly.js receives them, with
    the base64-packed arrays (``{"dtype", "bdata", "shape"}``) decoded into numpy arrays."""
    import base64
    import json

    import numpy as np

    def decode(value):
        if isinstance(value, dict) and "bdata" in value and "dtype" in value:
            a = np.frombuffer(base64.b64decode(value["bdata"]), dtype=np.dtype(value["dtype"]))
            shape = value.get("shape")
            return a.reshape([int(s) for s in str(shape).split(",")]) if shape else a
        if isinstance(value, dict):
            return {k: decode(v) for k, v in value.items()}
        if isinstance(value, list):
            return [decode(v) for v in value]
        return value

    import re

    # the figure's own call (plotly.js itself mentions Plotly.newPlot too): newPlot("id", [traces], ...)
    start = re.search(r'Plotly\.newPlot\(\s*(?=")', page).end()
    decoder = json.JSONDecoder()
    _, end = decoder.raw_decode(page, start)                           # the element id
    end = page.index("[", end)
    data, _ = decoder.raw_decode(page, end)
    return [decode(t) for t in data]


IN_REPO_REALDATA = Path(__file__).resolve().parent / "data" / "realdata"


def realdata_set(name: str):
    """The folder of one real-data set: ``realdata_root() / name`` when there, else the project's
    own copy ``tests/data/realdata/<name>`` (the sets whose licences allow it: ``opencv_left``,
    ``doosan_charuco`` reduced to 640x360; README there), else None."""
    root = realdata_root()
    for cand in ([root / name] if root is not None else []) + [IN_REPO_REALDATA / name]:
        if (cand / "target.yaml").is_file():
            return cand
    return None


def sigint_deliverable():
    """``preexec_fn`` of a child a test will Ctrl-C: SIGINT back to its default. A runner started as a
    background job of a non-interactive shell (``cmd &`` in a script, nohup) has SIGINT ignored, a child
    inherits that, and its Python then never raises KeyboardInterrupt: the Ctrl-C would do nothing."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)
