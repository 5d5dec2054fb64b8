"""Calibration-error sweeps: exact perturbation magnitudes, magnitude 0 == plain evaluation, CLI."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import torch

from adapter.checkpoint import save_checkpoint
from adapter.model import AdapterConfig, AnyviewMeter
from episodes.loader import DatasetStore
from rigtools.camera import Camera
from rigtools.cli import main
from rigtools.se3 import invert, rotation_angle

from experiments.evaluate import EvalSpec, evaluate
from experiments.sweep import PerturbedStore, SweepSpec, budget_json, error_budget, perturbation_fn, run_sweep


@pytest.fixture(scope="module")
def geo_model():
    torch.manual_seed(0)
    model = AnyviewMeter(AdapterConfig(geometry="patch+qk", attention="block+self-readout", image_size=64))
    with torch.no_grad():  # leave the zero init so that rays change predictions
        for p in model.ray_encoder.parameters():
            p.add_(0.05 * torch.randn_like(p))
    return model


CAM = Camera(64, 64, "pinhole", np.array([[60.0, 0, 31.5], [0, 60.0, 31.5], [0, 0, 1]]), np.zeros(0))


@pytest.mark.parametrize("kind,mag", [("rot_deg", 2.0), ("trans_mm", 5.0), ("focal_pct", 1.0), ("principal_px", 3.0)])
def test_perturbation_has_the_exact_magnitude(kind, mag):
    T = np.broadcast_to(np.eye(4), (3, 4, 4)).copy()
    T[:, :3, 3] = [[0.1, 0.2, 0.3], [0.0, 0.1, 0.2], [0.3, 0.0, 0.1]]
    cam2, T2 = perturbation_fn(kind, mag, seed=1)("cam0", CAM, T)
    D = invert(T[0]) @ T2[0]
    np.testing.assert_allclose(invert(T[1]) @ T2[1], D, atol=1e-12)        # one Delta for all frames
    if kind == "rot_deg":
        assert rotation_angle(D[:3, :3]) == pytest.approx(np.radians(mag), abs=1e-12)
        np.testing.assert_allclose(D[:3, 3], 0, atol=1e-15)
    elif kind == "trans_mm":
        assert np.linalg.norm(D[:3, 3]) * 1e3 == pytest.approx(mag, abs=1e-9)
        np.testing.assert_allclose(D[:3, :3], np.eye(3), atol=1e-15)
    elif kind == "focal_pct":
        assert abs(cam2.K[0, 0] / CAM.K[0, 0] - 1) * 100 == pytest.approx(mag)
        assert cam2.K[1, 1] / CAM.K[1, 1] == pytest.approx(cam2.K[0, 0] / CAM.K[0, 0])
    else:
        assert np.hypot(cam2.K[0, 2] - CAM.K[0, 2], cam2.K[1, 2] - CAM.K[1, 2]) == pytest.approx(mag)


def test_same_camera_same_error_other_camera_other_error():
    T = np.eye(4)[None]
    f = perturbation_fn("rot_deg", 1.0, seed=3)
    _, a1 = f("cam0", CAM, T)
    _, a2 = perturbation_fn("rot_deg", 1.0, seed=3)("cam0", CAM, T)
    _, b = f("canonical", CAM, T)
    _, c = perturbation_fn("rot_deg", 1.0, seed=4)("cam0", CAM, T)
    np.testing.assert_array_equal(a1, a2)
    assert np.abs(a1 - b).max() > 1e-6 and np.abs(a1 - c).max() > 1e-6


def test_magnitude_zero_reproduces_the_plain_evaluation(geo_model, synth_data):
    store = DatasetStore(synth_data, image_size=64)
    spec = EvalSpec(views=2, split="test")
    plain = evaluate(geo_model, store, spec)
    zero = evaluate(geo_model, PerturbedStore(store, perturbation_fn("rot_deg", 0.0, seed=0)), spec)
    assert [c["pred"] for c in zero["per_clip"]] == [c["pred"] for c in plain["per_clip"]]
    assert zero["mae"] == plain["mae"] and zero["tau_a"] == plain["tau_a"]
    moved = evaluate(geo_model, PerturbedStore(store, perturbation_fn("rot_deg", 5.0, seed=0)), spec)
    assert moved["mae"] != plain["mae"]
    result = run_sweep(geo_model, store, spec, SweepSpec(magnitudes={"rot_deg": (0.0, 5.0)}, seeds=2), progress=False)
    rows0 = [r for r in result["rows"] if r["magnitude"] == 0]
    assert len(rows0) == 2 and all(r["mae"] == plain["mae"] and r["tau_a"] == plain["tau_a"] for r in rows0)


def test_sweep_cli_writes_csv_and_plot(geo_model, synth_data, tmp_path, capsys):
    ckpt = save_checkpoint(geo_model, tmp_path / "ckpt")
    out = tmp_path / "sweep"
    assert main(["sweep", "--checkpoint", str(ckpt), "--data", str(synth_data), "--out", str(out), "--rot-deg",
                 "0,1", "--trans-mm", "0,5", "--seeds", "2", "--views", "2"]) == 0
    assert "clock baseline MAE" in capsys.readouterr().out
    rows = list(csv.DictReader(open(out / "sweep.csv")))
    assert list(rows[0]) == ["kind", "magnitude", "seed", "mae", "tau_a"]
    assert len(rows) == 2 * 2 * 2
    assert (out / "sweep.png").stat().st_size > 1000
    budget = json.loads((out / "budget.json").read_text())
    detail = json.loads((out / "budget_interval.json").read_text())
    assert set(budget) == {"rot_deg", "trans_mm"} and all(isinstance(v, float) for v in budget.values())
    assert all(detail[k]["budget"] == budget[k] and detail[k]["low"] <= budget[k] <= detail[k]["high"] for k in budget)
    assert json.loads((out / "sweep.json").read_text())["budget"] == detail
    sweep = json.loads((out / "sweep.json").read_text())
    assert sweep["clock_mae"] > 0 and all(detail[k]["clock_mae"] == sweep["clock_mae"] for k in budget)

    def no_nan(name):
        raise AssertionError(f"{name} in sweep.json: JSON has no NaN")
    json.loads((out / "sweep.json").read_text(), parse_constant=no_nan)   # strict JSON (NaN written as null)
    capsys.readouterr()
    assert main(["sweep", "--checkpoint", str(ckpt), "--data", str(synth_data), "--out", str(out),
                 "--covariance-scale", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--rig" in err[0]
    assert main(["sweep", "--checkpoint", str(ckpt), "--data", str(synth_data), "--out", str(out),
                 "--rot-deg", "a,b"]) == 2
    capsys.readouterr()
    assert main(["sweep", "--checkpoint", str(ckpt), "--data", str(synth_data), "--out", str(out),
                 "--rot-deg", "0,1", "--budget-threshold", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--budget-threshold" in err[0]


def _result(costs: dict[str, dict[float, list[float]]], base: float = 0.1, sigma: dict | None = None) -> dict:
    rows = [{"kind": k, "magnitude": m, "seed": s, "mae": base + c, "tau_a": 0.5}
            for k, by_mag in costs.items() for m, cs in by_mag.items() for s, c in enumerate(cs)]
    return {"rows": rows, "baseline": {"mae": base}, "sigma": sigma or {}}


def test_error_budget_is_the_last_magnitude_below_the_threshold():
    res = _result({"rot_deg": {0.0: [0, 0], 1.0: [0.002, 0.004], 5.0: [0.006, 0.012], 10.0: [0.03, 0.05]},
                   "trans_mm": {0.0: [0, 0], 10.0: [0.0, 0.001], 100.0: [0.005, 0.004]},
                   "focal_pct": {0.0: [0, 0], 1.0: [0.02, 0.03], 5.0: [0.0, 0.0]}},
                  sigma={"rot_deg": 0.5})
    b = error_budget(res, threshold=0.01)
    assert budget_json(b) == {"rot_deg": 5.0, "trans_mm": 100.0, "focal_pct": 0.0}
    # mean cost at 5 deg is 0.009: inside; at 10 deg 0.04: out. Later recoveries do not count
    assert b["rot_deg"]["reached"] and not b["trans_mm"]["reached"] and b["focal_pct"]["reached"]
    assert b["rot_deg"]["mean_cost"] == pytest.approx([0.0, 0.003, 0.009, 0.04])
    assert b["rot_deg"]["sigmas_inside"] == pytest.approx(10.0) and b["trans_mm"]["sigmas_inside"] is None
    # seed resampling: seed 1 alone costs 0.012 at 5 deg (budget 1), seed 0 alone 0.006 (budget 5)
    assert (b["rot_deg"]["low"], b["rot_deg"]["high"]) == (1.0, 5.0)
    assert (b["trans_mm"]["low"], b["trans_mm"]["high"]) == (100.0, 100.0)
    assert budget_json(error_budget(res, threshold=0.005))["rot_deg"] == 1.0
    assert budget_json(error_budget(res, threshold=0.05))["rot_deg"] == 10.0
    with pytest.raises(ValueError):
        error_budget(res, threshold=0.0)


def test_error_budget_threshold_is_exclusive():
    res = _result({"rot_deg": {0.0: [0.0], 2.0: [0.0625], 4.0: [0.125]}}, base=0.25)   # exact in binary
    assert budget_json(error_budget(res, threshold=0.0625)) == {"rot_deg": 0.0}
    assert budget_json(error_budget(res, threshold=0.0626)) == {"rot_deg": 2.0}


def test_clock_baseline_in_the_budget_and_the_plot():
    """Where the model's mean MAE reaches the clock baseline's; the plot draws the clock's MAE."""
    from experiments.sweep import sweep_figure

    res = _result({"rot_deg": {0.0: [0, 0], 10.0: [0.01, 0.03], 30.0: [0.04, 0.06], 60.0: [0.1, 0.1]},
                   "trans_mm": {0.0: [0, 0], 100.0: [0.0, 0.01]}}, base=0.1)
    res["clock_mae"] = 0.15
    b = error_budget(res)
    # mean MAE 0.1, 0.12, 0.15, 0.2: at 30 deg it equals the clock's (at or above counts)
    assert b["rot_deg"]["clock_reached_at"] == 30.0 and b["rot_deg"]["clock_mae"] == 0.15
    assert b["trans_mm"]["clock_reached_at"] is None                     # stays below the clock
    assert budget_json(b) == {"rot_deg": 0.0, "trans_mm": 100.0}          # budget.json: numbers only
    res["clock_mae"] = 0.09                                              # the clock already beats the model
    assert error_budget(res)["rot_deg"]["clock_reached_at"] == 0.0
    del res["clock_mae"]
    assert error_budget(res)["rot_deg"]["clock_reached_at"] is None
    res["clock_mae"] = 0.15
    fig = sweep_figure(res, budget=error_budget(res))
    mae_axes = fig.axes[:2]                                              # top row: MAE per kind
    for ax in mae_axes:
        flat = [ln for ln in ax.get_lines() if ln.get_label().startswith("clock baseline")]
        assert len(flat) == 1 and list(flat[0].get_ydata()) == [0.15, 0.15]
    assert "reaches the clock at 30" in mae_axes[0].get_title()
    assert not any(ln.get_label().startswith("clock") for ax in fig.axes[2:] for ln in ax.get_lines())
    import matplotlib.pyplot as plt
    plt.close(fig)


def test_sweep_refuses_nan_magnitudes_its_rig_as_output_a_foreign_folder_and_a_model_without_rays(
        geo_model, synth_data, tmp_path, capsys):
    """NaN magnitudes left invalid JSON and a traceback; a rig named like a sweep file inside --out was
    replaced by the budget; a folder of the user's files was written into; a checkpoint without rays gave a
    budget that every magnitude meets (exit 0)."""
    import shutil

    ckpt = save_checkpoint(geo_model, tmp_path / "ckpt")
    base = ["sweep", "--checkpoint", str(ckpt), "--data", str(synth_data), "--seeds", "1"]

    def one_line(*words):
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and all(w in err[0] for w in words), err

    assert main(base + ["--out", str(tmp_path / "s"), "--rot-deg", "0,nan"]) == 2
    one_line("--rot-deg", "finite")
    rig_dir = tmp_path / "rigdir"
    rig_dir.mkdir()
    shutil.copy("examples/franka_rig.yaml", rig_dir / "budget.json")
    before = (rig_dir / "budget.json").read_bytes()
    assert main(base + ["--out", str(rig_dir), "--rig", str(rig_dir / "budget.json"), "--rot-deg", "0,1"]) == 2
    one_line("overwrite an input")
    assert (rig_dir / "budget.json").read_bytes() == before
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "sweep.csv").write_text("my own table")
    assert main(base + ["--out", str(mine), "--rot-deg", "0,1"]) == 2
    one_line("not a sweep's")
    assert (mine / "sweep.csv").read_text() == "my own table"
    assert not (tmp_path / "s").exists()
    from adapter.model import AdapterConfig, AnyviewMeter
    plain = save_checkpoint(AnyviewMeter(AdapterConfig(image_size=64)), tmp_path / "plain")
    assert main(["sweep", "--checkpoint", str(plain), "--data", str(synth_data), "--out", str(tmp_path / "s"),
                 "--rot-deg", "0,1"]) == 2
    one_line("uses no rays")
    assert main(base + ["--out", str(tmp_path / "s"), "--rig", "examples/franka_rig.yaml", "--covariance-scale",
                        "0,1"]) == 2
    one_line("franka_rig.yaml", "no camera has a calibration covariance")


def test_the_largest_default_principal_point_shifts_sweep_small_images():
    """The default magnitudes reach principal_px 100: on a 128 px camera that moves the principal point
    outside the image in most directions. In memory that camera is a usable (if absurd) lens, and the
    sweep evaluates it; refusing it (as a written rig is refused) stopped the whole sweep."""
    from experiments.sweep import perturbation_fn

    cam = Camera(128, 128, "pinhole", [[100.0, 0, 63.5], [0, 100.0, 63.5], [0, 0, 1]], [])
    T = np.broadcast_to(np.eye(4), (3, 4, 4))
    for seed in range(3):
        moved, _ = perturbation_fn("principal_px", 100, seed)("front", cam, T)
        assert np.hypot(moved.K[0, 2] - 63.5, moved.K[1, 2] - 63.5) == pytest.approx(100)
        assert moved.principal_point_problem() is not None        # outside the image: evaluated anyway
