"""Intrinsics calibration report: four figures and one self-contained HTML page.

``write_intrinsics_report(result, out_dir, camera_name=..., images_not_found=...)`` writes into
``out_dir`` (created if missing):

- ``residuals.png``: every used corner's residual (projected minus observed) drawn as an arrow at
  the observed corner over the image frame, lengthened by a stated factor, beside a true-scale
  scatter of all residuals with a circle at the overall rms.
- ``coverage.png``: corners per image cell (16 x 12 cells) as a heat map with every used corner
  dotted; the title gives ``coverage_fraction`` (the share of the 8 x 6 cells with a corner).
- ``per_view.png``: the rms of each used view (name order) with a line at the overall rms;
  rejected views and their reasons are listed in the legend, not drawn as bars.
- ``uncertainty.png``: the projection-uncertainty map and the cross-validation difference map,
  each with a colour bar in px; a panel that was not computed is left out, and when neither was
  computed the figure is a placeholder saying so (the file set is always the same five files, so
  no stale figure from an earlier run survives in the folder).
- ``index.html``: the summary (camera, model, K and distortion with standard deviations, rms,
  warnings, views with the detector that found each, rejections with reasons, images without a
  target, coverage, model selection with each set's excess over the best and its standard
  error, the cross-validation summary) and the four figures with a caption each. Relative links and inline
  CSS only; every user-controlled string is escaped.

Every file is rendered to a temporary name in ``out_dir`` and renamed into place
(``rigtools.io.atomic_path``); the page is written last, so it never links a missing figure.
Figures are ``matplotlib.figure.Figure`` objects on the Agg canvas: no pyplot state is touched.
"""

from __future__ import annotations

import html
import math
import sys
import textwrap
from pathlib import Path

import matplotlib
import numpy as np

from rigtools.errors import InputError
from rigtools.io import atomic_path

from .intrinsics import IntrinsicsResult, coverage_counts, grid_pixels

FIGURES = ("residuals.png", "coverage.png", "per_view.png", "uncertainty.png")
COVERAGE_CELLS = (16, 12)          # (columns, rows) of the coverage heat map
FRACTION_CELLS = (8, 6)            # the cells coverage_fraction is computed over (intrinsics.py)
OPENCV_COEFFS = ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4", "tau_x", "tau_y")
FISHEYE_COEFFS = ("k1", "k2", "k3", "k4")
MAX_LEGEND_REJECTED = 12
DPI = 110


# ---- small helpers ------------------------------------------------------------------------------

def _mpl(s: object) -> str:
    """A string matplotlib draws literally (a ``$`` would otherwise start mathtext)."""
    return str(s).replace("$", r"\$")


def _e(s: object) -> str:
    return html.escape(str(s), quote=True)


def _frame(ax, width: int, height: int) -> None:
    """Image axes: the whole image (pixel centres at integers), y down, square pixels."""
    ax.set_xlim(-0.5, width - 0.5)
    ax.set_ylim(height - 0.5, -0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")


def _new_figure(figsize):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: Path) -> None:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=DPI, bbox_inches="tight", pad_inches=0.15)


def _all_residuals(result: IntrinsicsResult) -> tuple[np.ndarray, np.ndarray]:
    """(P, 2) observed corners and (P, 2) residuals of the used views, finite rows only."""
    names = [n for n in sorted(result.residuals_px) if n in result.observed_uv]
    if not names:
        return np.zeros((0, 2)), np.zeros((0, 2))
    uv = np.concatenate([np.asarray(result.observed_uv[n], dtype=float).reshape(-1, 2) for n in names])
    r = np.concatenate([np.asarray(result.residuals_px[n], dtype=float).reshape(-1, 2) for n in names])
    ok = np.all(np.isfinite(uv), axis=1) & np.all(np.isfinite(r), axis=1)
    return uv[ok], r[ok]


def _arrow_scale(r: np.ndarray, width: int, height: int) -> float:
    """A round factor (1, 2 or 5 x 10^k, at least 1) that makes the p95 residual ~6% of the diagonal."""
    if not len(r):
        return 1.0
    p95 = float(np.percentile(np.linalg.norm(r, axis=1), 95))
    if p95 <= 0:
        return 1.0
    raw = 0.06 * math.hypot(width, height) / p95
    if raw <= 1:
        return 1.0
    k = math.floor(math.log10(raw))
    for m in (5, 2, 1):
        if m * 10**k <= raw:
            return float(m * 10**k)
    return float(10**k)


def _fmt_scale(scale: float) -> str:
    return f"{scale:g}" if scale < 1e6 else f"{scale:.0e}"


def _coefficient_names(model: str, n: int) -> list[str]:
    names = FISHEYE_COEFFS if model == "fisheye" else OPENCV_COEFFS
    return [names[i] if i < len(names) else f"d{i}" for i in range(n)]


def _std(result: IntrinsicsResult) -> dict[str, float]:
    try:
        return result.std
    except (ValueError, IndexError, TypeError):
        return {}


# ---- figures ------------------------------------------------------------------------------------

def _residuals_figure(result: IntrinsicsResult, path: Path) -> float:
    cam = result.camera
    uv, r = _all_residuals(result)
    scale = _arrow_scale(r, cam.width, cam.height)
    aspect = cam.height / cam.width
    fig = _new_figure((11.5, max(3.5, 7.2 * aspect) + 0.8))
    ax, sc = fig.subplots(1, 2, gridspec_kw={"width_ratios": [2.4, 1.0]})
    _frame(ax, cam.width, cam.height)
    mag = np.linalg.norm(r, axis=1)
    if len(r):
        q = ax.quiver(uv[:, 0], uv[:, 1], r[:, 0] * scale, r[:, 1] * scale, mag, angles="xy",
                      scale_units="xy", scale=1.0, cmap="viridis", width=0.0025)
        fig.colorbar(q, ax=ax, label="residual length (px)", shrink=0.85)
    else:
        ax.text(0.5, 0.5, "no residuals", ha="center", va="center", transform=ax.transAxes)
    ax.set_title(f"residuals (projected - observed), arrows x{_fmt_scale(scale)}")

    rms = result.rms_px
    if len(r):
        sc.scatter(r[:, 0], r[:, 1], s=4, alpha=0.5, color="tab:blue", linewidths=0)
    lim = max(float(np.max(np.abs(r))) if len(r) else 0.0, rms if np.isfinite(rms) else 0.0, 1e-3) * 1.1
    if np.isfinite(rms) and rms > 0:
        from matplotlib.patches import Circle
        sc.add_patch(Circle((0, 0), rms, fill=False, color="tab:red", lw=1.5, label=f"rms {rms:.3f} px"))
        sc.legend(loc="upper right", fontsize=8)
    sc.axhline(0, color="0.6", lw=0.6)
    sc.axvline(0, color="0.6", lw=0.6)
    sc.set_xlim(-lim, lim)
    sc.set_ylim(lim, -lim)      # image orientation: +v down
    sc.set_aspect("equal")
    sc.set_xlabel("du (px)")
    sc.set_ylabel("dv (px)")
    sc.set_title(f"all {len(r)} residuals, true scale")
    _save(fig, path)
    return scale


def _coverage_figure(result: IntrinsicsResult, path: Path) -> None:
    cam = result.camera
    uvs = [np.asarray(u, dtype=float).reshape(-1, 2) for _, u in sorted(result.observed_uv.items())]
    counts = coverage_counts(uvs, cam.width, cam.height, COVERAGE_CELLS)
    fig = _new_figure((8.0, max(3.0, 8.0 * cam.height / cam.width) + 0.5))
    ax = fig.subplots()
    _frame(ax, cam.width, cam.height)
    cmap = matplotlib.colormaps["magma_r"].with_extremes(bad="0.85")
    im = ax.imshow(np.ma.masked_equal(counts, 0), cmap=cmap, interpolation="nearest",
                   extent=(-0.5, cam.width - 0.5, cam.height - 0.5, -0.5), vmin=0.5 if counts.max() else 0,
                   vmax=max(int(counts.max()), 1))
    fig.colorbar(im, ax=ax, label=f"corners per cell ({COVERAGE_CELLS[0]}x{COVERAGE_CELLS[1]} cells)", shrink=0.85)
    if uvs:
        allu = np.concatenate(uvs)
        ax.scatter(allu[:, 0], allu[:, 1], s=2.5, color="tab:blue", linewidths=0, alpha=0.9)
    frac = result.coverage_fraction
    ax.set_title(f"coverage {100 * frac:.0f}% ({FRACTION_CELLS[0]}x{FRACTION_CELLS[1]} cells with a corner), "
                 f"{sum(len(u) for u in uvs)} corners")
    _save(fig, path)


def _per_view_figure(result: IntrinsicsResult, path: Path) -> None:
    from matplotlib.lines import Line2D

    names = sorted(result.per_view_rms_px)
    vals = np.array([result.per_view_rms_px[n] for n in names], dtype=float)
    fig = _new_figure((min(max(6.0, 0.22 * len(names) + 2.5), 30.0), 4.2))
    ax = fig.subplots()
    x = np.arange(len(names))
    ax.bar(x, vals, color="tab:blue", label="used view")
    ax.set_xticks(x, [_mpl(n) for n in names], rotation=90, fontsize=7 if len(names) > 30 else 8)
    ax.set_xlim(-0.75, max(len(names), 1) - 0.25)
    handles, labels = ax.get_legend_handles_labels()
    if np.isfinite(result.rms_px):
        ln = ax.axhline(result.rms_px, color="tab:red", lw=1.5)
        handles.append(ln)
        labels.append(f"overall rms {result.rms_px:.3f} px")
    rejected = sorted(result.views_rejected.items())
    blank = Line2D([], [], ls="none", marker="x", color="tab:gray")
    for name, reason in rejected[:MAX_LEGEND_REJECTED]:
        handles.append(blank)
        labels.append(_mpl(textwrap.shorten(f"rejected {name}: {reason}", 90, placeholder=" ...")))
    if len(rejected) > MAX_LEGEND_REJECTED:
        handles.append(blank)
        labels.append(f"... and {len(rejected) - MAX_LEGEND_REJECTED} more rejected (see index.html)")
    if not rejected:
        handles.append(blank)
        labels.append("no view rejected")
    ax.legend(handles, labels, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    ax.set_ylabel("reprojection rms (px)")
    ax.set_title(f"per-view rms, {len(names)} views used, {len(rejected)} rejected")
    _save(fig, path)


def _map_panel(fig, ax, cam, values: np.ndarray, title: str, label: str) -> None:
    values = np.asarray(values, dtype=float)
    gh, gw = values.shape
    g = grid_pixels(cam.width, cam.height, (gw, gh))
    du = (cam.width - 1) / max(gw - 1, 1)
    dv = (cam.height - 1) / max(gh - 1, 1)
    extent = (-du / 2, cam.width - 1 + du / 2, cam.height - 1 + dv / 2, -dv / 2)
    m = np.ma.masked_invalid(values)
    cmap = matplotlib.colormaps["viridis"].with_extremes(bad="0.85")
    im = ax.imshow(m, cmap=cmap, extent=extent, interpolation="bilinear")
    fig.colorbar(im, ax=ax, label=label, shrink=0.85)
    finite = values[np.isfinite(values)]
    if gh >= 2 and gw >= 2 and finite.size and np.ptp(finite) > 0:
        cs = ax.contour(g[..., 0], g[..., 1], m, levels=6, colors="white", linewidths=0.7)
        ax.clabel(cs, fontsize=7, fmt="%.2g")
    _frame(ax, cam.width, cam.height)
    ax.set_title(title)


def _uncertainty_figure(result: IntrinsicsResult, path: Path) -> None:
    cam = result.camera
    panels = []
    if result.uncertainty_px is not None:
        panels.append((result.uncertainty_px, "projection uncertainty (1-sigma, worst direction)", "px"))
    cv = result.cross_validation
    if cv is not None and cv.get("map_px") is not None:
        panels.append((cv["map_px"], f"cross-validation diff: median {cv.get('median_px', float('nan')):.3f} px, "
                                     f"p95 {cv.get('p95_px', float('nan')):.3f} px", "px"))
    h = max(3.0, 5.2 * cam.height / cam.width) + 0.8
    if not panels:
        fig = _new_figure((6.0, 2.0))
        ax = fig.subplots()
        ax.axis("off")
        ax.text(0.5, 0.5, "projection uncertainty and cross-validation diff:\nnot computed",
                ha="center", va="center", fontsize=12, transform=ax.transAxes)
        _save(fig, path)
        return
    fig = _new_figure((6.2 * len(panels), h))
    axes = np.atleast_1d(fig.subplots(1, len(panels)))
    for ax, (values, title, label) in zip(axes, panels):
        _map_panel(fig, ax, cam, values, title, label)
    _save(fig, path)


# ---- the page -----------------------------------------------------------------------------------

CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Helvetica, Arial, sans-serif; margin: 2em auto;
       max-width: 1200px; padding: 0 1em; color: #222; line-height: 1.4; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; } h2 { font-size: 1.2em; margin-top: 1.6em; border-bottom: 1px solid #ddd; }
table { border-collapse: collapse; margin: 0.5em 0; font-size: 0.92em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.7em; text-align: left; vertical-align: top; }
th { background: #f3f3f3; } td.num { text-align: right; font-variant-numeric: tabular-nums; font-family: monospace; }
tr.chosen td { background: #e6f4e6; font-weight: 600; }
pre { background: #f7f7f7; padding: 0.6em; overflow-x: auto; }
figure { margin: 1.2em 0; } figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { font-size: 0.92em; color: #444; max-width: 60em; }
.none { color: #777; font-style: italic; }
"""


def _table(header: list[str], rows: list[list[str]], *, num_cols: tuple[int, ...] = (),
           row_classes: list[str] | None = None, empty: str = "none") -> str:
    """An HTML table; cells are escaped here."""
    if not rows:
        return f'<p class="none">{_e(empty)}</p>'
    out = ["<table>", "<tr>" + "".join(f"<th>{_e(h)}</th>" for h in header) + "</tr>"]
    for i, row in enumerate(rows):
        cls = f' class="{_e(row_classes[i])}"' if row_classes and row_classes[i] else ""
        cells = "".join(f'<td class="num">{_e(c)}</td>' if j in num_cols else f"<td>{_e(c)}</td>"
                        for j, c in enumerate(row))
        out.append(f"<tr{cls}>{cells}</tr>")
    out.append("</table>")
    return "\n".join(out)


def _parameter_rows(result: IntrinsicsResult) -> list[list[str]]:
    cam = result.camera
    std = _std(result)
    rows = []
    for name, value in (("fx", cam.fx), ("fy", cam.fy), ("cx", cam.cx), ("cy", cam.cy)):
        s = std.get(name)
        rows.append([name, f"{value:.4f}", "fixed" if s is None else f"{s:.3g}"])
    for i, (name, value) in enumerate(zip(_coefficient_names(cam.model, len(cam.dist)), cam.dist)):
        s = std.get(f"dist{i}")
        rows.append([name, f"{value:.6g}", "fixed" if s is None else f"{s:.3g}"])
    return rows


def _fmt_px(v) -> str:
    try:
        return f"{float(v):.3f} px"
    except (TypeError, ValueError):
        return "n/a"


def _html(result: IntrinsicsResult, *, camera_name: str, images_not_found: dict[str, str], title: str | None,
          arrow_scale: float) -> str:
    cam = result.camera
    heading = title if title is not None else f"Intrinsics calibration: {camera_name}"
    terms = list(result.distortion_terms)
    n_corners = sum(len(np.asarray(u).reshape(-1, 2)) for u in result.observed_uv.values())
    n_dropped = sum(int(v) for v in result.corners_rejected.values())
    unc = None if result.uncertainty_px is None else np.asarray(result.uncertainty_px, dtype=float)
    unc_f = None if unc is None else unc[np.isfinite(unc)]
    cv = result.cross_validation

    summary = [
        ["camera", camera_name],
        ["model", cam.model],
        ["image size", f"{cam.width} x {cam.height} px"],
        ["distortion terms estimated", ", ".join(terms) if terms else "none"],
        ["reprojection rms", _fmt_px(result.rms_px)],
        ["views used", str(len(result.views_used))],
        ["views rejected", str(len(result.views_rejected))],
        ["images without a target", str(len(images_not_found))],
        ["corners used", str(n_corners)],
        ["corners rejected as outliers", str(n_dropped)],
        ["coverage", f"{100 * result.coverage_fraction:.1f}% of {FRACTION_CELLS[0]}x{FRACTION_CELLS[1]} image cells "
                     "hold a corner"],
    ]
    if unc_f is not None and unc_f.size:
        summary.append(["projection uncertainty (1-sigma)", f"median {np.median(unc_f):.3f} px, "
                                                            f"max {unc_f.max():.3f} px"])
    else:
        summary.append(["projection uncertainty (1-sigma)", "not computed"])
    if cv is not None:
        summary.append(["cross-validation diff", f"median {_fmt_px(cv.get('median_px'))}, p95 "
                                                 f"{_fmt_px(cv.get('p95_px'))}, max {_fmt_px(cv.get('max_px'))}"])
    else:
        summary.append(["cross-validation diff", "not computed"])

    K = cam.K
    kmat = "\n".join("[" + ", ".join(f"{v:14.6f}" for v in row) + "]" for row in K)
    dist = "[" + ", ".join(f"{v:.8g}" for v in cam.dist) + "]"

    sel_rows, sel_cls = [], []
    for row in result.selection:
        d = list(row.get("distortion", []))
        chosen = d == terms
        excess = (f"+{row['excess_px']:.4f} +- {row['excess_se_px']:.4f} px"
                  if row.get("excess_px") is not None and row.get("excess_se_px") is not None else "-")
        sel_rows.append([", ".join(d) if d else "none", _fmt_px(row.get("heldout_rms_px")), excess,
                         "chosen" if chosen else ""])
        sel_cls.append("chosen" if chosen else "")
    sel_empty = ("no model selection was run (distortion terms given by the configuration, or too few views "
                 f"for cross-validation); estimated: {', '.join(terms) if terms else 'none'}")

    corner_rows = [[n, str(int(c)), str(len(np.asarray(result.observed_uv[n]).reshape(-1, 2)))
                    if n in result.observed_uv else "-"] for n, c in sorted(result.corners_rejected.items())]

    methods = getattr(result, "detection_methods", {}) or {}
    view_rows = [[n, _fmt_px(result.per_view_rms_px[n]),
                  str(len(np.asarray(result.observed_uv[n]).reshape(-1, 2))) if n in result.observed_uv else "-",
                  methods.get(n, "-")]
                 for n in sorted(result.per_view_rms_px)]

    if cv is not None:
        cv_text = (f"<p>Two models fitted to disjoint halves of the views (alternate views), compared after the "
                   f"best-fitting relative rotation: median {_e(_fmt_px(cv.get('median_px')))}, p95 "
                   f"{_e(_fmt_px(cv.get('p95_px')))}, max {_e(_fmt_px(cv.get('max_px')))}. Values near the "
                   f"projection uncertainty mean the data agree with themselves; much larger values mean the "
                   f"model cannot describe the lens or the views are inconsistent.</p>")
    else:
        cv_text = '<p class="none">not computed (diagnostics off, or fewer than 6 used views)</p>'

    scale = _fmt_scale(arrow_scale)
    have_unc = result.uncertainty_px is not None
    have_cv = cv is not None and cv.get("map_px") is not None
    if have_unc or have_cv:
        parts = []
        if have_unc:
            parts.append("the uncertainty panel is the 1-sigma (worst direction) of where a fixed camera-frame "
                         "direction projects, from the intrinsics covariance alone, pessimistic where a rotation "
                         "could absorb it")
        if have_cv:
            parts.append("the cross-validation panel is how far apart two models fitted to disjoint halves of the "
                         "views send the same direction after the best relative rotation, which should be no "
                         "larger than a few times the uncertainty")
        unc_caption = "Uncertainty: " + "; ".join(parts) + " (grey = no valid projection)."
    else:
        unc_caption = ("Uncertainty: not computed (the calibration ran with diagnostics off), so this figure is "
                       "only a placeholder.")
    captions = {
        "residuals.png": (f"Residuals: each arrow starts at an observed corner and points to where the calibrated "
                          f"model projects it, lengthened x{scale} (colour = length in px), and the right panel "
                          f"shows every residual at true scale with a circle at the rms; random scatter is "
                          f"detection noise, while swirls or arrows growing toward the edges mean the model is "
                          f"missing something."),
        "coverage.png": (f"Coverage: corners per image cell ({COVERAGE_CELLS[0]}x{COVERAGE_CELLS[1]} cells, grey "
                         f"= none) with every used corner dotted; the model is measured only where corners were "
                         f"seen and extrapolated in grey regions, typically the image corners."),
        "per_view.png": ("Per-view rms: the reprojection rms of each used view (in name order) against the "
                         "overall rms (red line), where a bar far above the line points to blur or a bad "
                         "detection, and rejected views are listed in the legend instead of drawn."),
        "uncertainty.png": unc_caption,
    }
    figures = "\n".join(
        f'<figure><img src="{_e(name)}" alt="{_e(name[:-4])}"><figcaption>{_e(captions[name])}</figcaption></figure>'
        for name in FIGURES)

    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>{_e(heading)}</title>
<style>{CSS}</style>
</head>
<body>
<h1>{_e(heading)}</h1>
<p>Camera <b>{_e(camera_name)}</b>, {_e(cam.model)} model, reprojection rms <b>{_e(_fmt_px(result.rms_px))}</b>
over {len(result.views_used)} views.</p>

<h2>Summary</h2>
{_table(["item", "value"], summary)}

<h2>Intrinsics</h2>
{_table(["parameter", "value", "std (1-sigma)"], _parameter_rows(result), num_cols=(1, 2))}
<p>"fixed" = not estimated (held at the value shown). Standard deviations are from the parameter covariance,
marginal over the board poses.</p>
<pre>K =
{_e(kmat)}
dist = {_e(dist)}</pre>

<h2>Warnings</h2>
{_table(["warning"], [[w] for w in getattr(result, "warnings", [])], empty="none")}

<h2>Views used</h2>
{_table(["image", "rms", "corners", "detected by"], view_rows, num_cols=(1, 2), empty="none")}

<h2>Rejected views</h2>
{_table(["image", "reason"], [[n, r] for n, r in sorted(result.views_rejected.items())], empty="none")}

<h2>Images without a target</h2>
{_table(["image", "reason"], [[n, r] for n, r in sorted(images_not_found.items())], empty="none")}

<h2>Corners rejected as outliers</h2>
{_table(["image", "corners rejected", "corners kept"], corner_rows, num_cols=(1, 2), empty="none")}

<h2>Distortion-model selection</h2>
<p>The simplest set whose held-out rms exceeds the best one's by no more than one standard error
(paired over the held-out views) is chosen.</p>
{_table(["distortion terms", "held-out rms", "above the best (+- standard error)", ""], sel_rows, num_cols=(1, 2),
        row_classes=sel_cls, empty=sel_empty)}

<h2>Cross-validation</h2>
{cv_text}

<h2>Figures</h2>
{figures}
</body>
</html>
"""


# ---- entry point --------------------------------------------------------------------------------

def write_intrinsics_report(result: IntrinsicsResult, out_dir: str | Path, *, camera_name: str,
                            images_not_found: dict[str, str], title: str | None = None) -> Path:
    """Write the calibration report (four PNG figures and ``index.html``) into ``out_dir``.

    Args:
        result: the calibration.
        out_dir: folder to write into; created (with parents) if missing. Existing report files
            there are replaced, each atomically.
        camera_name: the camera's name in the rig.
        images_not_found: image name -> why no target was found in it.
        title: page title; default ``Intrinsics calibration: <camera_name>``.

    Returns:
        Path of ``index.html``.

    Raises:
        InputError: ``out_dir`` exists and is not a folder.
    """
    if "matplotlib.pyplot" not in sys.modules:
        matplotlib.use("Agg")   # headless; never switch the backend of a live pyplot session
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError("is not a folder; give a folder for the report", source=out)
    out.mkdir(parents=True, exist_ok=True)
    scale = _residuals_figure(result, out / "residuals.png")
    _coverage_figure(result, out / "coverage.png")
    _per_view_figure(result, out / "per_view.png")
    _uncertainty_figure(result, out / "uncertainty.png")
    page = out / "index.html"
    text = _html(result, camera_name=camera_name, images_not_found=dict(images_not_found), title=title,
                 arrow_scale=scale)
    with atomic_path(page) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return page


# ---- hand-eye ------------------------------------------------------------------------------

def _handeye_figure(result, path: Path) -> None:
    fig = _new_figure((11, 3.8))
    ax1, ax2 = fig.subplots(1, 2, width_ratios=[2, 1])
    names = sorted(result.per_capture_rms_px)
    vals = [result.per_capture_rms_px[n] for n in names]
    x = np.arange(len(names))
    loo = getattr(result, "loo", None)
    wid = 0.4 if loo else 0.8
    ax1.bar(x - (wid / 2 if loo else 0), vals, wid, color="#4c72b0", label="fitted (rms)")
    if loo:
        ax1.bar(x + wid / 2, [loo["per_capture"][n]["px"] for n in names], wid, color="#dd8452",
                label=f"left out, predicted (rms {loo['rms_px']:.2f} px)")
    ax1.axhline(result.rms_px, color="#c44e52", lw=1.2, label=f"overall rms {result.rms_px:.3f} px")
    ax1.set_xticks(x, [_mpl(n) for n in names], rotation=70, fontsize=7)
    ax1.set_ylabel("rms (px)")
    ax1.set_title("per-capture reprojection rms: fitted, and predicted with the capture left out")
    ax1.legend(fontsize=8)
    forms = [(n, v["rms_px"]) for n, v in result.closed_forms.items() if "rms_px" in v]
    ax2.barh([_mpl(n) for n, _ in forms], [v for _, v in forms],
             color=["#55a868" if n == result.method else "#8c8c8c" for n, _ in forms])
    ax2.axvline(result.rms_px, color="#c44e52", lw=1.2)
    ax2.set_xlabel("rms (px)")
    ax2.set_title("closed forms (green: best) vs refined (red)")
    _save(fig, path)


def _matrix_table(T: np.ndarray) -> str:
    """A matrix as an HTML table of right-aligned numbers."""
    rows = "".join("<tr>" + "".join(f'<td class="num">{v:.6f}</td>' for v in row) + "</tr>" for row in np.asarray(T))
    return f"<table>{rows}</table>"


def _selection_html(selection: dict | None) -> str:
    """One paragraph on the ``auto`` estimator's choice (empty when no choice was made)."""
    if not selection:
        return ""
    loo = ", ".join(f"{_e(k)} {v:.3f} px" for k, v in selection["leave_one_out_rms_px"].items())
    if "tied_mean" in selection and selection["chosen"] == "tied mean":
        return (f"<p>Chosen by the leave-one-capture-out prediction ({loo}): the mean of those within one paired "
                f"standard error of the best ({_e(', '.join(selection['tied_mean']['members']))}), its own "
                "leave-one-out within that tie.</p>")
    return (f"<p>Chosen by the leave-one-capture-out prediction ({loo}): {_e(selection['chosen'])}, the smallest "
            f"spread among those within one paired standard error of the best ({_e(', '.join(selection['ties']))})."
            "</p>")


def _joint_offsets_html(jo: dict | None) -> str:
    """The ``KINEMATIC`` candidate's joint offsets (``HandEyeResult.joint_offsets``), or nothing."""
    if jo is None:
        return ""
    rows = [[f"joint {k + 1}", f"{v:+.4f}", f"{s:.4f}"] for k, (v, s) in enumerate(zip(jo["deg"], jo["std_deg"]))]
    used = ("used: the hand-eye transform above is for the arm with these offsets added to its joints"
            if jo["used"] else "not chosen: the transform above is for the nominal kinematics")
    return (f"<h2>Joint offsets</h2><p>Constant offsets of the joints freed with the hand-eye "
            f"({jo['determined']} of {len(jo['deg'])} determined by the session; the others are 0); {_e(used)}.</p>"
            + _table(["joint", "offset (deg)", "std (deg)"], rows, num_cols=(1, 2)))


def write_handeye_report(result, out_dir: str | Path, *, camera_name: str, skipped: dict[str, str],
                         scene=None) -> Path:
    """A one-page hand-eye report (``index.html``, ``handeye.png`` and, given ``scene``, ``rig.png``).

    Args:
        result: the ``HandEyeResult``.
        out_dir: the report folder (created).
        camera_name: the camera's name.
        skipped: capture -> why it was not used.
        scene: a ``rigtools.draw.RigScene`` of the session (``calib.show.handeye_result_scene``):
            the robot at the captures, the camera's frustums and the board, drawn in 3D from two
            views as ``rig.png`` and as an interactive view in the page; None leaves them out.
    """
    if "matplotlib.pyplot" not in sys.modules:
        matplotlib.use("Agg")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError("is not a folder; give a folder for the report", source=out)
    out.mkdir(parents=True, exist_ok=True)
    _handeye_figure(result, out / "handeye.png")
    rig_figure = ""
    if scene is not None:
        from rigtools.draw import draw_scene, interactive_view_html
        draw_scene(scene, out / "rig.png")
        what = ("the camera's viewing pyramid at each capture (mounted on the link) and the fixed board"
                if result.mode == "eye-in-hand" else "the fixed camera's viewing pyramid and the board the link carried "
                "at each capture")
        rig_figure = ('<h2>The calibrated rig</h2><figure><img src="rig.png" alt="rig in 3D"><figcaption>The robot '
                      f"at the captures (grey chain through the link origins), {_e(what)}, from two viewpoints; "
                      "the thick pyramid edge is the image's top (OpenCV frame: x right, y down, z forward). A "
                      "camera looking away from the board or a board off in space means a wrong mode, link or "
                      "convention.</figcaption></figure>" + interactive_view_html(scene))
    key = "T_link_cam" if result.mode == "eye-in-hand" else "T_world_cam"
    std = result.std_deg_mm
    forms = [[n, _fmt_px(v["rms_px"]) if "rms_px" in v else v.get("rejected", "")] for n, v in result.closed_forms.items()]
    jk = getattr(result, "jackknife_std", None)
    wp = getattr(result, "whole_procedure", None)
    std_rows = [[k, f"{v:.4f}", f"{jk[k]:.4f}" if jk else "-", f"{v / jk[k]:.2f}" if jk and jk[k] > 0 else "-",
                 f"{wp['std'][k]:.4f}" if wp else "-"] for k, v in std.items()]
    loo = getattr(result, "loo", None)
    cap_rows = [[n, f"{result.per_capture_rms_px[n]:.3f}",
                 f"{loo['per_capture'][n]['px']:.3f}" if loo else "-", f"{loo['per_capture'][n]['mm']:.2f}" if loo else "-"]
                for n in sorted(result.per_capture_rms_px)]
    noise = getattr(result, "noise", None) or {}
    cons = getattr(result, "consistency", None) or {}
    noise_rows = ([["corner noise (px)", f"{noise['sigma_px']:.3f}"],
                   ["robot-pose noise per capture (mm, per axis)", f"{noise['robot_pose_mm']:.3f}"],
                   ["robot-pose noise per capture (deg, per axis)", f"{noise['robot_pose_deg']:.4f}"],
                   ["corners down-weighted (Huber)", str(noise["corners_downweighted"])],
                   ["estimated from the session", "yes" if noise["estimated"] else "no (assumed)"]] if noise else [])
    noise_rows += [[k.replace("_", " "), f"{v:.3f}"] for k, v in cons.items()]
    body = [f"<h1>Hand-eye calibration: {_e(camera_name)}</h1>",
            f"<p>{_e(result.mode)}; best closed form <b>{_e(result.method)}</b>, then gtsam "
            f"(<b>{_e(result.estimator)}</b>); rms {result.rms_px:.3f} px over {len(result.captures_used)} "
            f"captures.</p>" + _selection_html(result.selection),
            f"<h2>{_e(key)}</h2>", _matrix_table(result.T),
            "<p>Reported std (from the noise model estimated from this session"
            + (", plus the intrinsics' own uncertainty" if (result.noise or {}).get("intrinsics_uncertainty_included")
               else "") + ") beside the jackknife std "
            "(the spread of the estimate when each capture is left out in turn, intrinsics held fixed).</p>",
            _table(["axis", "reported std", "jackknife std", "ratio", "whole-procedure jackknife"], std_rows,
                   num_cols=(1, 2, 3, 4)),
            (f"<p>Whole-procedure jackknife: everything refitted from scratch on {wp['folds']} leave-out subsets "
             f"(the estimator chosen inside each); reported std: {_e(result.std_source)} (a ratio above "
             + (", ".join(f"{a.split('_')[0]} {b:.2f}x" for a, b in wp["bound_std_ratio_per_axis"].items())
                if wp.get("bound_std_ratio_per_axis") else f"{wp['bound_std_ratio']:.2f}x")
             + f" is beyond what {wp['folds']} folds explain).</p>" if wp else ""),
            _joint_offsets_html(result.joint_offsets),
            "<h2>Noise model and consistency</h2>", _table(["quantity", "value"], noise_rows, num_cols=(1,)),
            "<h2>Captures: fitted and left-out prediction</h2>"
            + (f"<p>Leave-one-capture-out prediction: rms {loo['rms_px']:.3f} px, {loo['rms_mm']:.2f} mm at the "
               "board: the truth-free error to trust; a capture far above the others disagrees with the rest.</p>"
               if loo else ""),
            _table(["capture", "fitted rms (px)", "left out: predicted rms (px)", "left out: at the board (mm)"],
                   cap_rows, num_cols=(1, 2, 3)),
            "<h2>Warnings</h2>" + (_table(["warning"], [[w] for w in result.warnings]) if result.warnings
                                   else '<p class="none">none</p>'),
            "<h2>Closed forms</h2>", _table(["method", "rms (px) or why rejected"], forms,
                                            row_classes=["chosen" if f[0] == result.method else "" for f in forms]),
            "<h2>Captures rejected</h2>", _table(["capture", "reason"], [[k, v] for k, v in
                                                                          sorted(result.captures_rejected.items())]),
            "<h2>Captures skipped</h2>", _table(["row", "reason"], [[k, v] for k, v in sorted(skipped.items())]),
            '<figure><img src="handeye.png" alt="residuals"><figcaption>Left: reprojection rms of each capture '
            "after the joint refinement; a capture far above the line was paired with the wrong joint row or "
            "badly detected. Right: what each OpenCV closed form leaves, before refinement.</figcaption></figure>",
            rig_figure]
    page = out / "index.html"
    text = (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>Hand-eye: {_e(camera_name)}</title>"
            f"<style>{CSS}</style></head><body>" + "\n".join(body) + "</body></html>")
    with atomic_path(page) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return page
