"""Ctrl-C or SIGTERM during ``anyview demo`` ends it with one line and exit 130 / 143, and a second
demo into the same folder starts afresh."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from clitools import sigint_deliverable

pytest.importorskip("mani_skill")

ROOT = Path(__file__).resolve().parents[2]


def _start(out: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "rigtools.cli", "demo", "--quick", "--out", str(out)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=sigint_deliverable)


def _interrupt_during(proc: subprocess.Popen, stage: str, signum: int, *, after_s: float = 2.0) -> tuple[str, str]:
    """Send ``signum`` ``after_s`` seconds into the stage whose heading contains ``stage``."""
    out_lines = []
    deadline = time.time() + 240
    while time.time() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        out_lines.append(line)
        if line.startswith("== ") and stage in line:
            time.sleep(after_s)
            proc.send_signal(signum)
            break
    else:
        proc.kill()
        pytest.fail(f"stage {stage} never started")
    rest, err = proc.communicate(timeout=120)
    return "".join(out_lines) + rest, err


def _stderr_lines(err: str) -> list[str]:
    # progress bars redraw with carriage returns; what is left on each line is what a terminal shows
    return [ln.split("\r")[-1] for ln in err.splitlines() if ln.split("\r")[-1].strip()]


@pytest.mark.parametrize("signum,code,word", [(signal.SIGTERM, 143, "terminated"), (signal.SIGINT, 130, "interrupted")])
def test_interrupted_demo_exits_with_one_line_and_a_rerun_starts_afresh(tmp_path, signum, code, word):
    out = tmp_path / "demo"
    proc = _start(out)
    _, err = _interrupt_during(proc, "1/8", signum)
    assert proc.returncode == code, err
    assert "Traceback" not in err, err
    assert _stderr_lines(err)[-1] == f"anyview: {word}"
    assert (out / ".anyview-demo").is_file()       # still the demo's own folder
    # the second run replaces the interrupted one's folder instead of refusing it
    (out / "leftover.txt").write_text("from the interrupted run")
    proc = _start(out)
    _, err = _interrupt_during(proc, "1/8", signal.SIGTERM, after_s=0.5)
    assert proc.returncode == 143 and "Traceback" not in err, err
    assert not (out / "leftover.txt").exists()
