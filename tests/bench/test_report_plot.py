"""plot.png shows the verdict (issue 18, item 6): the published heading at its judged band's scale,
the instantaneous heading in its own panel with a stated filter, the verdict in the title, the
legends off the data."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from report_fixtures import synthetic_run  # noqa: E402

from bench.report import plot  # noqa: E402
from bench.report.artifacts import plot_run  # noqa: E402


@pytest.fixture(scope="module")
def passing():
    return synthetic_run(t_end_s=60.0)


@pytest.fixture(scope="module")
def failing():
    return synthetic_run(t_end_s=60.0, heading_offset_bands=3.0)


def _figure(run, **kw):
    _, cols, pred, tol, result = run
    return plot.figure(cols, pred, tol, result=result, **kw), result


def test_the_heading_panel_is_at_the_judged_bands_scale(passing):
    fig, result = _figure(passing)
    try:
        ax = fig.axes[2]
        w_mrad = result["thresholds"]["final"]["heading"]["band_rad"] * 1e3
        lo, hi = ax.get_ylim()
        assert -lo == pytest.approx(hi)
        assert w_mrad < hi <= 5 * w_mrad  # the band fills a readable share of the panel
        raw = np.asarray(passing[1]["heading_inst_err_rad"]) * 1e3
        lo3, hi3 = fig.axes[3].get_ylim()
        assert hi3 - lo3 < 0.5 * (raw.max() - raw.min())  # the raw scatter does not set the scale
        labels = [t.get_text() for t in fig.axes[3].get_legend().get_texts()]
        assert any("s centred moving mean" in t for t in labels)  # the filter is stated
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)


def test_the_verdict_is_in_the_title(passing, failing):
    for run, word in ((passing, "verdict PASS"), (failing, "verdict FAIL")):
        fig, result = _figure(run)
        try:
            title = fig._suptitle.get_text()
            assert word in title
            if result["reasons"]:
                assert result["reasons"][0][:60] in title
        finally:
            import matplotlib.pyplot as plt

            plt.close(fig)


def test_a_failing_final_heading_is_in_view(failing):
    fig, result = _figure(failing)
    try:
        lo, hi = fig.axes[2].get_ylim()
        w = result["thresholds"]["final"]["heading"]["band_rad"] * 1e3
        dev = (result["error"]["heading_rad"] - result["predicted"]["heading_rad"]) * 1e3
        assert lo < dev < hi and hi <= 5 * w
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)


def test_no_legend_overlaps_its_axes(passing):
    fig, _ = _figure(passing)
    try:
        fig.canvas.draw()
        r = fig.canvas.get_renderer()
        for ax in fig.axes:
            leg = ax.get_legend()
            assert leg is not None
            lb, ab = leg.get_window_extent(r), ax.get_window_extent(r)
            assert not lb.overlaps(ab), (ax.get_ylabel(), lb, ab)
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)


def test_without_a_verdict_the_tolerance_is_shown_and_the_title_says_no_verdict(passing):
    _, cols, pred, tol, _ = passing
    fig = plot.figure(cols, pred, tol, result=None, title="x: errors")
    try:
        assert fig._suptitle.get_text() == "x: errors"
        assert any("tolerance band" in t.get_text() for t in fig.axes[0].get_legend().get_texts())
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)


def test_plot_run_writes_a_png(passing, tmp_path):
    _, cols, pred, tol, result = passing
    p = tmp_path / "plot.png"
    plot_run(p, cols, pred, tol, result=result)
    assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [q.name for q in tmp_path.iterdir()] == ["plot.png"]  # no temporary left


def test_plot_run_writes_nothing_when_told_not_to_keep_it(passing, tmp_path):
    # the finalisation's keep: a signal came while the figure was drawn, its title's verdict no longer stands
    _, cols, pred, tol, result = passing
    p = tmp_path / "plot.png"
    asked = []
    assert plot_run(p, cols, pred, tol, result=result, keep=lambda: asked.append(1) or False) is False
    assert asked == [1] and list(tmp_path.iterdir()) == []
    assert plot_run(p, cols, pred, tol, result=result, keep=lambda: True) is True and p.exists()


def test_the_png_is_savefigs_tight_png(passing):
    # one layout pass fewer than savefig(bbox_inches="tight"), the same picture
    import io

    import matplotlib.pyplot as plt
    from PIL import Image

    from bench.report.plot import draw_run, figure

    _, cols, pred, tol, result = passing
    ours = Image.open(io.BytesIO(draw_run(cols, pred, tol, result=result)))
    fig = figure(cols, pred, tol, result=result)
    try:
        buf = io.BytesIO()
        fig.savefig(buf, dpi=110, format="png", bbox_inches="tight")
    finally:
        plt.close(fig)
    theirs = Image.open(io.BytesIO(buf.getvalue()))
    assert ours.size == theirs.size and ours.mode == theirs.mode
    assert np.array_equal(np.asarray(ours), np.asarray(theirs))  # pixel for pixel (only the zlib level differs)


def test_moving_mean_is_centred_and_nan_aware():
    t = np.arange(10) * 1.0
    y = np.arange(10.0)
    y[5] = np.nan
    f = plot.moving_mean(t, y, 3.0)
    assert f[2] == pytest.approx(2.0) and f[5] == pytest.approx(5.0)  # (4 + 6) / 2
    assert len(plot.moving_mean(t[:2], y[:2], 100.0)) == 2
