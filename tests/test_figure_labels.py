"""Figures a reader can read: the checker that every chapter figure passes at save time.

`thesis_repro.app.figures.save_figure` draws each figure once and runs `check_figure` on it;
tests/test_notebooks.py executes every chapter with THESIS_REPRO_FIGURE_CHECK=error, so every
figure of every chapter is checked there without extra chapter runs.  The tests here show that
the checker catches each defect it is meant to catch (a checker that passes everything would
make that execution meaningless) and passes a figure without them.
"""
import json

import numpy as np
import pytest

from thesis_repro.app.figures import (
    FigureCheckError, caption_line, check_figure, new_figure, read_figure_meta, save_figure)

META = dict(N=16, samples=2, scale="quick")


def _good():
    fig, ax = new_figure()
    x = np.linspace(0.1, 1, 20)
    ax.plot(x, x ** 2, "o", label="simulation")
    ax.plot(x, x ** 2, "-", label="theory (Eq. 1)")
    ax.axhline(0.5, color="k", lw=0.5)       # a reference level is not a curve
    ax.set_xlabel("gamma")
    ax.set_ylabel("sigma [k_N]")
    ax.legend()
    return fig, ax


def test_clean_figure_passes():
    fig, _ = _good()
    assert check_figure(fig) == []


def test_missing_axis_labels_are_found():
    fig, ax = _good()
    ax.set_xlabel("")
    ax.set_ylabel("")
    probs = check_figure(fig)
    assert any("no x axis label" in p for p in probs)
    assert any("no y axis label" in p for p in probs)


def test_shared_y_label_serves_the_row():
    fig, ax = new_figure(1, 2, sharey=True)
    for a in ax:
        a.plot([1, 2], [3, 4])
        a.set_xlabel("omega [1/t0]")
    ax[0].set_ylabel("D [t0]")
    assert check_figure(fig) == []


def test_unnamed_theory_curve_is_found():
    """Fig. 3.10's former defect: simulation curves named, the theory curve beside it not."""
    fig, ax = _good()
    ax.plot([0.2, 0.4], [0.1, 0.2], "x--")
    ax.legend()
    probs = check_figure(fig)
    assert any("without a label is not named in a legend" in p for p in probs), probs


def test_labelled_curve_without_legend_is_found():
    fig, ax = _good()
    ax.get_legend().remove()
    probs = check_figure(fig)
    assert sum("is not named in a legend" in p for p in probs) == 2


def test_colour_without_colour_bar_is_found_and_with_one_passes():
    """Fig. 3.3's former defect: rotation encoded by colour, no colour bar."""
    fig, ax = new_figure()
    sc = ax.scatter([0, 1, 2], [0, 1, 2], c=[0.1, 0.5, 0.9], cmap="coolwarm")
    ax.set_xlabel("x [d]")
    ax.set_ylabel("y [d]")
    assert any("no colour bar" in p for p in check_figure(fig))
    cb = fig.colorbar(sc, ax=ax)
    assert any("colour bar without a label" in p for p in check_figure(fig))
    cb.set_label("R_theta [1]")
    assert check_figure(fig) == []


def test_overlapping_tick_labels_are_found():
    """Fig. X.1's former defect: minor tick labels of a log axis spanning less than a decade,
    here forced to collide by a large font."""
    fig, ax = new_figure(figsize=(2.0, 2.0))
    ax.loglog([2e-3, 8e-3], [1, 2])
    ax.set_xlabel("t [s]")
    ax.set_ylabel("err [1]")
    ax.tick_params(axis="x", which="both", labelsize=14)
    probs = check_figure(fig)
    assert any(p.startswith("overlapping text") and "tick label" in p for p in probs), probs


def test_offset_text_on_axis_label_is_found():
    """Fig. G.3's former defect: the offset text '1e-5' of the x axis on the x label."""
    fig, ax = new_figure(figsize=(3, 2.5))
    ax.plot(1.0 + 1e-5 * np.arange(5), np.arange(5.0))
    ax.set_ylabel("lambda [k_N/m]")
    ax.set_xlabel("gamma - gamma_c" + " " * 60 + "x")   # a label long enough to reach it
    ax.xaxis.get_offset_text().set_fontsize(30)
    probs = check_figure(fig)
    assert any("offset text" in p for p in probs), probs


def test_save_figure_error_mode_raises_and_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv("THESIS_REPRO_FIGURE_CHECK", "error")
    fig, ax = _good()
    ax.set_ylabel("")
    with pytest.raises(FigureCheckError, match="no y axis label"):
        save_figure(fig, "fig_9_9", {"x": [1.0]}, META, outdir=tmp_path)
    assert not any(tmp_path.iterdir())


def test_save_figure_warn_mode_keeps_the_problems_and_a_caption(tmp_path, monkeypatch):
    monkeypatch.setenv("THESIS_REPRO_FIGURE_CHECK", "warn")
    fig, ax = _good()
    ax.set_ylabel("")
    with pytest.warns(UserWarning, match="no y axis label"):
        paths = save_figure(fig, "fig_9_9", {"x": [1.0]}, META, outdir=tmp_path,
                            caption="a test figure")
    meta = read_figure_meta(paths["csv"])
    assert meta["caption"] == "Fig. 9.9: a test figure. N = 16, 2 samples, quick scale."
    assert any("no y axis label" in p for p in meta["figure_check"])
    assert json.loads(json.dumps(meta))["N"] == 16


def test_bad_check_mode_is_rejected(tmp_path, monkeypatch):
    monkeypatch.setenv("THESIS_REPRO_FIGURE_CHECK", "sometimes")
    fig, _ = _good()
    with pytest.raises(ValueError, match="THESIS_REPRO_FIGURE_CHECK"):
        save_figure(fig, "fig_9_9", {"x": [1.0]}, META, outdir=tmp_path)


def test_caption_line_names_n_samples_scale():
    assert caption_line("fig_X_1", dict(N=128, samples=1, scale="paper")) == \
        "Fig. X.1. N = 128, 1 sample, paper scale."


def test_log_axis_rule_removes_minor_label_collisions():
    """save_figure applies tidy_log_axes: the colliding minor labels of the figure above are
    gone, and the axis still shows two labelled decades."""
    from thesis_repro.app.figures import tidy_log_axes
    fig, ax = new_figure(figsize=(2.0, 2.0))
    ax.loglog([2e-3, 8e-3], [1, 2])
    ax.set_xlabel("t [s]")
    ax.set_ylabel("err [1]")
    ax.tick_params(axis="x", which="both", labelsize=14)
    tidy_log_axes(fig)
    assert not [p for p in check_figure(fig) if "tick label" in p]
    lo, hi = ax.get_xlim()
    assert lo <= 1e-3 and hi >= 1e-2


def test_widened_log_axis_keeps_decade_labels_off_the_corners():
    """A widened axis ends a fifth of a decade beyond its decades: the corner x label (10^1 of
    N = 32 ... 128) no longer sits under the lowest y label of a panel spanning many decades."""
    from thesis_repro.app.figures import tidy_log_axes
    fig, (a, b) = new_figure(1, 2)
    for ax in (a, b):
        ax.loglog([32, 64, 128], [1e-17, 3e-12, 2e-9], "s-")
        ax.set(xlabel="N", ylabel="relative difference")
    tidy_log_axes(fig)
    lo, hi = b.get_xlim()
    assert lo < 10 < 1000 < hi and np.isclose(np.log10(10 / lo), 0.2)
    assert not [p for p in check_figure(fig) if "tick label" in p]


def test_lees_edwards_fold_and_quiver_field_pass_the_check():
    """fold_lees_edwards maps every image of a grain (x + k gamma L + m L, y + k L) to the same
    box position (to round-off of L = 10); a quiver field with its colour bar is a clean figure."""
    from thesis_repro.app.figures import (
        check_figure, fold_lees_edwards, new_figure, quiver_field, rotation_vlim)
    L, gamma = 10.0, 0.37
    rng = np.random.default_rng(0)
    q = rng.uniform(0, L, (20, 3))
    x0, y0 = fold_lees_edwards(q, L, gamma)
    img = q.copy()
    img[:, 0] += 2 * gamma * L + 3 * L     # the image two boxes up, three across
    img[:, 1] += 2 * L
    x1, y1 = fold_lees_edwards(img, L, gamma)
    dx = np.abs(x1 - x0)
    assert np.all((dx < 1e-12 * L) | (np.abs(dx - L) < 1e-12 * L)) and np.allclose(y1, y0)
    assert np.all((x0 >= 0) & (x0 < L) & (y0 >= 0) & (y0 < L))
    v = rng.normal(size=(20, 3))
    fig, ax = new_figure()
    sc = quiver_field(ax, x0, y0, v, vlim=rotation_vlim(v), title="field")
    fig.colorbar(sc, ax=ax, label="rotational component")
    assert check_figure(fig) == []
