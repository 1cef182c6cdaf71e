"""plot.png draws a long line through its min/max envelope (bench.report.plot.envelope): every
bin's minimum and maximum and every gap stay, in time order, and the picture is the same."""

from __future__ import annotations

import io

import numpy as np

from bench.report.plot import MAX_LINE_POINTS, envelope


def _series(n, seed=3):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.1
    y = np.cumsum(rng.normal(size=n)) * 0.01 + rng.normal(size=n) * 0.3
    y[n // 7:n // 7 + 10] = np.nan
    y[n // 5] = np.inf
    y[n // 2] = 8.0  # one spike: it must stay in the picture
    return t, y


def test_a_short_line_is_drawn_point_for_point():
    t, y = _series(MAX_LINE_POINTS)
    te, ye = envelope(t, y)
    assert te is t or np.array_equal(te, t)
    assert np.array_equal(ye, y, equal_nan=True)


def test_every_bins_extremes_and_every_gap_stay():
    n = 36_000  # an hour of 10 Hz rows
    t, y = _series(n)
    te, ye = envelope(t, y)
    assert len(ye) <= MAX_LINE_POINTS + 64  # two points a bin, plus the gaps and the ends
    assert np.all(np.diff(te) > 0)  # time order kept
    kept = set(np.round(te, 6))
    for i in np.flatnonzero(~np.isfinite(y)):
        assert round(t[i], 6) in kept  # the line still breaks there
    size = -(-2 * n // MAX_LINE_POINTS)
    for start in range(0, (n // size) * size, size):
        block = y[start:start + size]
        fin = np.isfinite(block)
        if fin.any():
            for j in (np.nanargmin(np.where(fin, block, np.nan)), np.nanargmax(np.where(fin, block, np.nan))):
                assert round(t[start + j], 6) in kept
    assert 8.0 in ye and np.nanmax(ye[np.isfinite(ye)]) == np.nanmax(y[np.isfinite(y)])


def test_the_picture_is_the_same():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    t, y = _series(36_000)

    def draw(tt, yy):
        fig, ax = plt.subplots(figsize=(11, 3))
        ax.plot(tt, yy, lw=1.3)
        ax.set_xlim(0, 3600)
        ax.set_ylim(-10, 10)
        buf = io.BytesIO()
        fig.savefig(buf, dpi=110, format="png")
        plt.close(fig)
        return np.asarray(Image.open(buf).convert("L"), int)

    full, thin = draw(t, y), draw(*envelope(t, y))
    assert full.shape == thin.shape
    # anti-aliased edges may move by a level or so; a pixel visibly different (> 1/4 of the grey
    # range) would be a lost excursion: measured 0.008 % of the pixels, allowed 0.1 %
    assert (np.abs(full - thin) > 64).mean() < 1e-3
