"""The reduced demo (``anyview demo --quick``) end to end, as CI runs it."""

from __future__ import annotations

import json
import math
import re

import pytest

from rigtools.cli import main

pytest.importorskip("mani_skill")


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "demo"
    assert main(["demo", "--quick", "--out", str(out)]) == 0
    return out


def test_report_shows_every_stage(demo):
    report = json.loads((demo / "report.json").read_text())
    stages = report["stages"]
    assert list(stages) == ["intrinsics", "handeye", "wrist_poses", "data", "train", "eval", "sweep", "report"]
    for cam in ("wrist", "fixed"):
        assert abs(stages["intrinsics"]["cameras"][cam]["fx_error_pct"]) < 0.5
        assert stages["handeye"]["cameras"][cam]["translation_error_mm"] < 5.0
        assert stages["handeye"]["cameras"][cam]["rotation_error_deg"] < 0.5
    assert stages["wrist_poses"]["poses"] == 21
    assert sum(stages["data"]["episodes"].values()) == 8 and stages["data"]["episodes"]["test"] >= 1
    methods = stages["eval"]["methods"]
    assert list(methods) == ["R0 (1 view)", "R1 (1 view)", "R1 (2 views, avg.)", "P1 (2 views)"]
    assert all(math.isfinite(m["mae"]) and m["clips"] >= 1 for m in methods.values())
    kinds = {r["kind"] for r in stages["sweep"]["rows"]}
    assert kinds == {"rot_deg", "trans_mm", "covariance"}
    zero = [r for r in stages["sweep"]["rows"] if r["magnitude"] == 0]
    assert all(r["mae"] == methods["P1 (2 views)"]["mae"] for r in zero)   # magnitude 0 == plain evaluation
    assert {"rot_deg", "trans_mm"} <= set(stages["sweep"]["sigma"])
    assert set(stages["sweep"]["budget"]) == kinds and all(v >= 0 for v in stages["sweep"]["budget"].values())


def test_report_html_figures_exist(demo):
    page = (demo / "report.html").read_text()
    srcs = re.findall(r"<img src='([^']+)'", page)
    assert any("residuals.png" in s for s in srcs) and any("handeye.png" in s for s in srcs)
    assert sum(s.endswith("_handeye_report/rig.png") for s in srcs) == 2    # the rig in 3D, per hand-eye session
    assert "<pre>" not in page and page.count("<table>") >= 4              # results are HTML tables
    assert "sweep/sweep.png" in srcs and any(s.startswith("eval/") for s in srcs)
    for s in srcs:
        assert (demo / s).is_file(), s
    for stage in ("Intrinsics", "Hand-eye", "Wrist poses", "Data", "Progress prediction", "sweep"):
        assert stage in page


def test_demo_refuses_a_folder_it_did_not_make(tmp_path, capsys):
    (tmp_path / "mine.txt").write_text("user data")
    assert main(["demo", "--quick", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a demo folder" in err[0]
    assert (tmp_path / "mine.txt").read_text() == "user data"
