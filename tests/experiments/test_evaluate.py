"""experiments.evaluate: clip formation, per-group summaries, tables, plots; ``anyview eval`` / ``compare``."""

from __future__ import annotations

import csv
import io
import json
import math

import numpy as np
import pytest
import torch

from experiments.evaluate import (EvalSpec, clip_views, evaluate, plot_clips, results_table, summarize_clips,
                                  write_metrics)
from experiments.metrics import paired_bootstrap
from rigtools.cli import main
from clitools import assert_one_line_error, run_cli  # noqa: E402

GROUPS = {"a": "seen-azimuth", "b": "far-azimuth", "c": "changed-fov", "canonical": "canonical"}
PNG = b"\x89PNG\r\n\x1a\n"


# ---- clip formation --------------------------------------------------------------------------

@pytest.mark.parametrize("spec, expected", [
    (EvalSpec(views=1), [["a"], ["b"], ["c"], ["canonical"]]),
    (EvalSpec(views=2), [["a", "canonical"], ["b", "canonical"], ["c", "canonical"]]),
    (EvalSpec(views=2, fusion="late"), [["a", "canonical"], ["b", "canonical"], ["c", "canonical"]]),
    (EvalSpec(views=1, fusion="late"), [["a", "canonical"], ["b", "canonical"], ["c", "canonical"]]),
    (EvalSpec(views=1, exclude_groups=("changed-fov",)), [["a"], ["b"], ["canonical"]]),
    (EvalSpec(views=1, exclude_groups=("canonical", "seen-azimuth")), [["b"], ["c"]]),
    (EvalSpec(views=2, exclude_groups=("changed-fov",)), [["a", "canonical"], ["b", "canonical"]]),
    (EvalSpec(views=2, fusion="late", exclude_groups=("far-azimuth", "changed-fov")), [["a", "canonical"]]),
    (EvalSpec(views=1, pair_with=None), [["a"], ["b"], ["c"], ["canonical"]]),
    # no paired camera: two-view clips take the cameras two by two
    (EvalSpec(views=2, pair_with=None), [["a", "b"], ["c", "canonical"]]),
    (EvalSpec(views=2, pair_with="wrist"), [["a", "b"], ["c", "canonical"]]),
], ids=["single", "joint", "late", "late-views1", "single-excl", "single-excl2", "joint-excl", "late-excl",
        "single-nopair", "joint-nopair", "joint-pair-missing"])
def test_clip_views(spec, expected):
    assert clip_views(GROUPS, spec) == expected


# ---- summaries -------------------------------------------------------------------------------

LAB = [0.0, 0.5, 1.0]


def hand_clips():
    """Four clips: e1 seen by a and canonical, e2 by a, e3 unlabeled."""
    return [
        # MAE (0.1 + 0 + 0.3) / 3; pairs C C C -> tau 1
        {"episode": "e1", "views": ["a"], "group": "seen-azimuth", "label": LAB, "pred": [0.1, 0.5, 0.7]},
        # MAE (0.2 + 0.3 + 0.2) / 3; pairs tie C C -> tau 2/3
        {"episode": "e1", "views": ["canonical"], "group": "canonical", "label": LAB, "pred": [0.2, 0.2, 0.8]},
        # MAE (0.6 + 0.1 + 0.5) / 3; pairs D D C -> tau -1/3
        {"episode": "e2", "views": ["a"], "group": "seen-azimuth", "label": LAB, "pred": [0.6, 0.4, 0.5]},
        {"episode": "e3", "views": ["a"], "group": "seen-azimuth", "label": None, "pred": [0.9, 0.0, 0.9]},
    ]


def test_summarize_clips_overall_and_per_group():
    m = summarize_clips(hand_clips())
    assert m["clips"] == 3
    assert m["mae"] == pytest.approx((0.4 / 3 + 0.7 / 3 + 0.4) / 3, abs=1e-12)
    assert m["tau_a"] == pytest.approx((1 + 2 / 3 - 1 / 3) / 3, abs=1e-12)
    assert set(m["groups"]) == {"seen-azimuth", "canonical"}
    seen, can = m["groups"]["seen-azimuth"], m["groups"]["canonical"]
    assert seen["clips"] == 2                                          # the unlabeled clip is not counted
    assert seen["mae"] == pytest.approx((0.4 / 3 + 0.4) / 2, abs=1e-12)
    assert seen["tau_a"] == pytest.approx((1 - 1 / 3) / 2, abs=1e-12)
    assert {k: can[k] for k in ("mae", "tau_a", "clips")} == pytest.approx({"mae": 0.7 / 3, "tau_a": 2 / 3,
                                                                          "clips": 1}, abs=1e-12)
    # sigma_view: only e1 has two clips; per-step |difference| / 2 = 0.05, 0.15, 0.05
    assert m["sigma_view"] == pytest.approx(0.25 / 3, abs=1e-12)
    # per-clip predictions are kept as JSON-able lists, unlabeled label stays None
    assert [c["episode"] for c in m["per_clip"]] == ["e1", "e1", "e2", "e3"]
    assert m["per_clip"][3]["label"] is None and m["per_clip"][0]["pred"] == [0.1, 0.5, 0.7]
    json.dumps(m)


def test_sigma_view_averages_over_episodes():
    clips = [{"episode": "e1", "views": ["a"], "group": "g", "label": None, "pred": [0.0, 0.0]},
             {"episode": "e1", "views": ["b"], "group": "g", "label": None, "pred": [1.0, 0.0]},     # 0.5, 0 -> 0.25
             {"episode": "e2", "views": ["a"], "group": "g", "label": None, "pred": [0.2, 0.2]},
             {"episode": "e2", "views": ["b"], "group": "g", "label": None, "pred": [0.2, 0.2]},     # 0
             {"episode": "e3", "views": ["a"], "group": "g", "label": None, "pred": [0.0, 1.0]}]     # one clip
    m = summarize_clips(clips)
    assert m["sigma_view"] == pytest.approx(0.125, abs=1e-12)
    assert m["clips"] == 0 and math.isnan(m["mae"])


def test_sigma_view_nan_with_one_clip_per_episode():
    m = summarize_clips([c for c in hand_clips() if c["views"] == ["a"]])
    assert math.isnan(m["sigma_view"])


# ---- tables and plots ------------------------------------------------------------------------

def metrics_for(groups: dict[str, tuple[float, float]], mae=0.1, tau=0.9, sigma=0.02):
    return {"mae": mae, "tau_a": tau, "sigma_view": sigma, "clips": 1,
            "groups": {g: {"mae": a, "tau_a": b, "clips": 1} for g, (a, b) in groups.items()}}


ROWS = [("p1", metrics_for({"changed-fov": (0.4, 0.5), "canonical": (0.05, 0.99), "far-azimuth": (0.3, 0.6),
                            "seen-azimuth": (0.1, 0.9), "edge-azimuth": (0.2, 0.8)})),
        ("r1", metrics_for({"seen-azimuth": (0.15, 0.85)}, mae=0.25, tau=0.5, sigma=float("nan")))]
ORDER = ["seen-azimuth", "edge-azimuth", "far-azimuth", "changed-fov", "canonical"]


def test_results_table_markdown():
    lines = results_table(ROWS, fmt="md").splitlines()
    assert lines[0] == "| method | " + " | ".join(ORDER) + " | all | sigma_view |"
    assert lines[1] == "|---" * 8 + "|"
    assert lines[2] == ("| p1 | 0.1000 / 0.900 | 0.2000 / 0.800 | 0.3000 / 0.600 | 0.4000 / 0.500 | "
                        "0.0500 / 0.990 | 0.1000 / 0.900 | 0.0200 |")
    assert lines[3] == "| r1 | 0.1500 / 0.850 | - | - | - | - | 0.2500 / 0.500 | - |"   # no spread: one camera
    assert len(lines) == 4


def test_results_table_html_is_a_table_with_the_markdown_cells():
    import re
    from html.parser import HTMLParser

    class Cells(HTMLParser):
        def __init__(self):
            super().__init__()
            self.rows, self.open = [], None

        def handle_starttag(self, tag, attrs):
            if tag == "tr":
                self.rows.append([])
            elif tag in ("td", "th"):
                self.open = ""

        def handle_endtag(self, tag):
            if tag in ("td", "th"):
                self.rows[-1].append(self.open)
                self.open = None

        def handle_data(self, data):
            if self.open is not None:
                self.open += data

    page = results_table(ROWS + [("<b>&", ROWS[1][1])], fmt="html")
    assert page.startswith("<table>") and "&lt;b&gt;&amp;" in page
    parser = Cells()
    parser.feed(page)
    md = [[c.strip() for c in line.strip("|").split("|")] for line in results_table(ROWS, fmt="md").splitlines()]
    assert parser.rows[:3] == [md[0]] + md[2:]
    assert parser.rows[3][0] == "<b>&" and not re.search(r"\|", page)


def test_results_table_only_groups_present():
    head = results_table([ROWS[1]], fmt="md").splitlines()[0]
    assert head == "| method | seen-azimuth | all | sigma_view |"


def test_results_table_csv():
    rows = list(csv.reader(io.StringIO(results_table(ROWS, fmt="csv"))))
    assert rows[0] == ["method"] + [f"{g}_{k}" for g in ORDER for k in ("mae", "tau_a")] + ["mae", "tau_a",
                                                                                           "sigma_view"]
    assert len(rows) == 3 and all(len(r) == len(rows[0]) for r in rows)
    p1 = dict(zip(rows[0], rows[1]))
    assert p1["method"] == "p1" and float(p1["far-azimuth_mae"]) == 0.3 and float(p1["canonical_tau_a"]) == 0.99
    r1 = dict(zip(rows[0], rows[2]))
    assert float(r1["seen-azimuth_tau_a"]) == 0.85 and r1["edge-azimuth_mae"] == ""   # missing: empty cell
    assert float(r1["mae"]) == 0.25 and r1["sigma_view"] == ""


def test_plot_clips_writes_png(tmp_path):
    m = summarize_clips(hand_clips())
    plot_clips(m, tmp_path / "curves.png", title="hand")
    assert (tmp_path / "curves.png").read_bytes()[:8] == PNG
    assert sorted(p.name for p in tmp_path.iterdir()) == ["curves.png"]          # no temporary left


def test_plot_clips_without_labels_writes_nothing(tmp_path):
    plot_clips(summarize_clips([hand_clips()[3]]), tmp_path / "curves.png")
    assert list(tmp_path.iterdir()) == []


def test_write_metrics_files_beside_json(tmp_path):
    # a dotted method name must not lose its middle part (r1.late.md, not r1.md)
    write_metrics(tmp_path / "r1.late.json", summarize_clips(hand_clips()), name="r1 late")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r1.late.csv", "r1.late.json", "r1.late.md",
                                                          "r1.late.png"]
    m = json.loads((tmp_path / "r1.late.json").read_text())
    assert m["clips"] == 3 and len(m["per_clip"]) == 4
    assert (tmp_path / "r1.late.md").read_text().splitlines()[2].startswith("| r1 late | ")


# ---- with a model: evaluate, anyview eval / compare ------------------------------------------

@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """The tiny model is fastest on one thread on a shared two-core machine."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def model():
    from adapter.model import AdapterConfig, AnyviewMeter
    return AnyviewMeter(AdapterConfig(image_size=64))


@pytest.fixture(scope="module")
def store(synth_data):
    from episodes.loader import DatasetStore
    return DatasetStore(synth_data, image_size=64)


@pytest.fixture(scope="module")
def single(model, store):
    return evaluate(model, store, EvalSpec(views=1, split="test"))


@pytest.fixture(scope="module")
def late(model, store):
    return evaluate(model, store, EvalSpec(views=2, fusion="late", split="test"))


TEST_EPISODES = ["ep008", "ep009", "ep010"]


def test_evaluate_single_view(single, store):
    assert single["clips"] == 3 * 2
    assert [(c["episode"], c["views"], c["group"]) for c in single["per_clip"]] == [
        (e, [v], g) for e in TEST_EPISODES for v, g in (("cam0", "seen-azimuth"), ("canonical", "canonical"))]
    assert {g: s["clips"] for g, s in single["groups"].items()} == {"seen-azimuth": 3, "canonical": 3}
    for k in ("mae", "tau_a", "sigma_view"):
        assert math.isfinite(single[k]), k
    for c in single["per_clip"]:
        np.testing.assert_allclose(c["label"], store.load(c["episode"]).progress, atol=1e-7)
        assert len(c["pred"]) == len(c["label"]) and all(0 <= p <= 1 for p in c["pred"])
    mae = np.mean([np.mean(np.abs(np.subtract(c["pred"], c["label"]))) for c in single["per_clip"]])
    assert single["mae"] == pytest.approx(mae, abs=1e-12)


def test_late_fusion_is_the_mean_of_single_views(single, late):
    assert late["clips"] == 3
    assert [(c["episode"], c["views"], c["group"]) for c in late["per_clip"]] == [
        (e, ["cam0", "canonical"], "seen-azimuth") for e in TEST_EPISODES]
    one = {(c["episode"], c["views"][0]): np.array(c["pred"]) for c in single["per_clip"]}
    for c in late["per_clip"]:
        expect = (one[(c["episode"], "cam0")] + one[(c["episode"], "canonical")]) / 2
        np.testing.assert_allclose(c["pred"], expect, atol=1e-6, rtol=0)


def test_evaluate_max_clips(model, store):
    m = evaluate(model, store, EvalSpec(views=1, split="test", max_clips=3))
    assert [(c["episode"], c["views"][0]) for c in m["per_clip"]] == [("ep008", "cam0"), ("ep008", "canonical"),
                                                                      ("ep009", "cam0")]


def test_evaluate_max_episodes_same_executions_for_every_clip_form(model, store):
    """A prefix of the split's episodes, whatever the clip form: methods stay paired."""
    first = [e.name for e in store.split("test")][:1]
    one = evaluate(model, store, EvalSpec(views=1, split="test", max_episodes=1))
    late = evaluate(model, store, EvalSpec(views=2, fusion="late", split="test", max_episodes=1))
    assert {c["episode"] for c in one["per_clip"]} == set(first) == {c["episode"] for c in late["per_clip"]}
    assert len(one["per_clip"]) == 2 and len(late["per_clip"]) == 1


@pytest.fixture(scope="module")
def checkpoint(model, tmp_path_factory):
    from adapter.checkpoint import save_checkpoint
    return save_checkpoint(model, tmp_path_factory.mktemp("run") / "r1" / "best")


def test_cli_eval_and_compare(checkpoint, synth_data, single, late, tmp_path, capsys):
    out = tmp_path / "single.json"
    rc, stdout, err = run_cli(["eval", "--checkpoint", checkpoint, "--data", synth_data, "--clip-types", "normal",
                               "--out", out], capsys)
    assert rc == 0, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["single.csv", "single.json", "single.md", "single.png"]
    m = json.loads(out.read_text())
    assert m["clips"] == 6 and m["spec"] == {"views": 1, "pair_with": "canonical", "fusion": "none", "split": "test",
                                             "clip_types": ["normal"]}
    # the checkpoint round trip predicts what the model in memory predicted
    assert [(c["episode"], c["views"]) for c in m["per_clip"]] == [(c["episode"], c["views"])
                                                                   for c in single["per_clip"]]
    for c, s in zip(m["per_clip"], single["per_clip"]):
        np.testing.assert_allclose(c["pred"], s["pred"], atol=1e-6, rtol=0)
    assert f"{m['mae']:.4f}" in stdout and "6 labeled clips" in stdout
    assert (tmp_path / "single.md").read_text().splitlines()[2].startswith("| r1 | ")   # the run folder's name
    assert (tmp_path / "single.png").read_bytes()[:8] == PNG

    # a = the one-view model (its canonical clips have no partner in b), b = its late fusion
    write_metrics(tmp_path / "late.json", late, name="late")
    cmp_out = tmp_path / "cmp.json"
    rc, stdout, err = run_cli(["compare", "--a", out, "--b", tmp_path / "late.json", "--n-boot", 300,
                               "--out", cmp_out], capsys)
    assert rc == 0, err
    res = json.loads(cmp_out.read_text())
    for metric in ("mae", "tau_a"):
        expect = paired_bootstrap(m["per_clip"], late["per_clip"], metric=metric, n_boot=300, seed=0)
        assert res["overall"][metric] == pytest.approx(expect, abs=1e-12)
        o = res["overall"][metric]
        assert o["n_episodes"] == 3 and o["low"] <= o["high"]
        # matched on (episode, cam0): a's cam0 clips against the fused (cam0, canonical) clips
        cam0 = [c for c in m["per_clip"] if c["views"] == ["cam0"]]
        assert res["groups"]["seen-azimuth"][metric] == pytest.approx(
            paired_bootstrap(cam0, late["per_clip"], metric=metric, n_boot=300, seed=0), abs=1e-12)
    assert "canonical" not in res["groups"]
    assert "3 episodes" in stdout


def test_cli_eval_missing_data(checkpoint, tmp_path, capsys):
    missing = tmp_path / "no_data"
    rc, _, err = run_cli(["eval", "--checkpoint", checkpoint, "--data", missing, "--out", tmp_path / "m.json"],
                         capsys)
    assert_one_line_error(rc, err, missing, "dataset folder")
    assert list(tmp_path.iterdir()) == []


def test_cli_eval_missing_output_folder_fails_before_evaluating(checkpoint, synth_data, tmp_path, capsys,
                                                                 monkeypatch):
    import experiments.evaluate as ev

    def boom(*a, **k):
        raise AssertionError("evaluated although the output folder is missing")

    monkeypatch.setattr(ev, "evaluate", boom)
    rc, _, err = run_cli(["eval", "--checkpoint", checkpoint, "--data", synth_data, "--out",
                          tmp_path / "no" / "m.json"], capsys)
    assert_one_line_error(rc, err, "no", "output folder does not exist")


def test_cli_compare_different_data(tmp_path, capsys):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps(summarize_clips(hand_clips())))
    b.write_text(json.dumps(summarize_clips([dict(c, episode="x" + c["episode"]) for c in hand_clips()])))
    rc, _, err = run_cli(["compare", "--a", a, "--b", b, "--out", tmp_path / "c.json"], capsys)
    assert_one_line_error(rc, err, b, "no labeled clips in common")
    assert not (tmp_path / "c.json").exists()


def test_cli_compare_without_per_clip(tmp_path, capsys):
    a = tmp_path / "a.json"
    a.write_text(json.dumps({"mae": 0.1}))
    rc, _, err = run_cli(["compare", "--a", a, "--b", a, "--out", tmp_path / "c.json"], capsys)
    assert_one_line_error(rc, err, a, "per_clip")


def test_cli_compare_several_seeds(tmp_path, capsys):
    clips = hand_clips()
    paths_a, paths_b = [], []
    for s, shift in enumerate((0.0, 0.05, 0.1)):
        pa, pb = tmp_path / f"a{s}.json", tmp_path / f"b{s}.json"
        worse = [dict(c, pred=[min(1.0, p + shift) for p in c["pred"]]) for c in clips]
        pa.write_text(json.dumps(summarize_clips(worse)))
        pb.write_text(json.dumps(summarize_clips(clips)))
        paths_a.append(pa)
        paths_b.append(pb)
    rc, stdout, _ = run_cli(["compare", "--a", *paths_a, "--b", *paths_b, "--n-boot", 300,
                             "--out", tmp_path / "c.json"], capsys)
    assert rc == 0 and "3 seeds" in stdout
    res = json.loads((tmp_path / "c.json").read_text())
    mae = res["overall"]["mae"]
    assert mae["n_seeds"] == 3 and len(mae["per_seed"]) == 3
    assert mae["per_seed"][0] == pytest.approx(0.0, abs=1e-12)
    assert mae["diff"] == pytest.approx(np.mean(mae["per_seed"]), abs=1e-12)
    assert mae["low"] <= mae["diff"] <= mae["high"]
    assert res["a"] == [str(p) for p in paths_a]


def test_cli_compare_unequal_seed_counts(tmp_path, capsys):
    a = tmp_path / "a.json"
    a.write_text(json.dumps(summarize_clips(hand_clips())))
    rc, _, err = run_cli(["compare", "--a", a, a, "--b", a, "--out", tmp_path / "c.json"], capsys)
    assert rc == 2 and "--a has 2 files and --b 1" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "c.json").exists()


def test_cli_eval_never_writes_into_its_inputs(checkpoint, synth_data, tmp_path, capsys):
    """--out and the .md / .csv / .png written beside it must not land on or inside the dataset or the
    checkpoint: ``--out DATA/ep000/cam0/000000.json`` would have overwritten the frame 000000.png."""
    ep = sorted(p for p in synth_data.iterdir() if p.is_dir())[0]
    frame = sorted((ep / sorted(p.name for p in ep.iterdir() if p.is_dir())[0]).glob("*.png"))[0]
    before = frame.read_bytes(), (synth_data / "dataset.json").read_bytes()
    for out in (synth_data / "dataset.json", frame.with_suffix(".json"), checkpoint / "m.json"):
        rc, _, err = run_cli(["eval", "--checkpoint", checkpoint, "--data", synth_data, "--out", out], capsys)
        assert_one_line_error(rc, err, "choose another --out")
    assert (frame.read_bytes(), (synth_data / "dataset.json").read_bytes()) == before
    rc, _, err = run_cli(["sweep", "--checkpoint", checkpoint, "--data", synth_data, "--out", synth_data / "sw"],
                         capsys)
    assert_one_line_error(rc, err, "inside")
    assert not (synth_data / "sw").exists()


def test_cli_eval_with_no_labelled_clip_is_refused(checkpoint, tmp_path, capsys):
    from episodes.synthetic import synthetic_dataset

    data = synthetic_dataset(tmp_path / "d", n_train=1, n_val=0, n_test=1, frames=4, size_px=64)
    manifest = json.loads((data / "dataset.json").read_text())
    for e in manifest["episodes"]:
        if e["split"] == "test":
            path = data / e["name"] / "episode.json"
            ep = json.loads(path.read_text())
            path.write_text(json.dumps(dict(ep, progress=None)))
    # the manifest still says labelled: found after the evaluation, from the episodes themselves
    rc, _, err = run_cli(["eval", "--checkpoint", checkpoint, "--data", data, "--out", tmp_path / "m.json"], capsys)
    assert rc == 2 and err.strip().splitlines()[-1].endswith("nothing to score (unlabelled episodes have progress "
                                                             "null)"), err
    for e in manifest["episodes"]:
        if e["split"] == "test":
            e["labeled"] = False
    (data / "dataset.json").write_text(json.dumps(manifest))
    rc, _, err = run_cli(["eval", "--checkpoint", checkpoint, "--data", data, "--out", tmp_path / "m.json"], capsys)
    assert_one_line_error(rc, err, "no labelled episode in split 'test'")
    assert not (tmp_path / "m.json").exists()


def test_cli_compare_refuses_other_labels_and_malformed_clips(tmp_path, capsys):
    """Two evaluations of different data can share episode names: paired only when each clip's labels and
    frames agree (before: a 'significant' interval for one model on two datasets)."""
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps(summarize_clips(hand_clips())))
    other = [dict(c, label=[1 - v for v in c["label"]]) if c["label"] is not None else c for c in hand_clips()]
    b.write_text(json.dumps(summarize_clips(other)))
    rc, _, err = run_cli(["compare", "--a", a, "--b", b, "--out", tmp_path / "c.json"], capsys)
    assert_one_line_error(rc, err, "b.json", "other labels or frames", "not evaluated on the same data")
    moved = [dict(c, frames=list(range(len(c["pred"])))[::-1]) for c in hand_clips()]
    a2 = tmp_path / "a2.json"
    a2.write_text(json.dumps(summarize_clips([dict(c, frames=list(range(len(c["pred"])))) for c in hand_clips()])))
    b.write_text(json.dumps(summarize_clips(moved)))
    rc, _, err = run_cli(["compare", "--a", a2, "--b", b, "--out", tmp_path / "c.json"], capsys)
    assert_one_line_error(rc, err, "other labels or frames")
    for broken, said in [({"per_clip": "x"}, "per_clip must be a list"),
                         ({"per_clip": [{"views": ["cam0"], "pred": [0.1]}]}, "per_clip[0] has no episode"),
                         ({"per_clip": [{"episode": "e", "views": ["cam0"], "pred": ["abc"]}]}, "finite numbers"),
                         ({"per_clip": [{"episode": "e", "views": ["cam0"], "pred": [0.1, 0.2], "label": [0.0]}]},
                          "as many as pred")]:
        b.write_text(json.dumps(broken))
        rc, _, err = run_cli(["compare", "--a", a, "--b", b, "--out", tmp_path / "c.json"], capsys)
        assert_one_line_error(rc, err, "b.json", said)
    rc, _, err = run_cli(["compare", "--a", a, "--b", a2, "--n-boot", 0, "--out", tmp_path / "c.json"], capsys)
    assert_one_line_error(rc, err, "--n-boot must be at least 1")
    assert not (tmp_path / "c.json").exists()
