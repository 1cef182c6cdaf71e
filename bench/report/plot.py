"""plot.png of a run: the errors against time, each at its judged band's own scale, the verdict in the title.

:func:`draw_run` returns the figure as PNG bytes (the HTML report embeds them; ``plot_run`` in
:mod:`bench.report.artifacts` writes them atomically). Four panels, legends below each axes (never
over the data):

1. roll error [urad]: the DUT, the oracle, the judged band around the oracle;
2. pitch error [urad]: the same;
3. the published (averaged, eq 22) heading error minus the oracle's prediction [mrad]: the quantity
   the verdict judges, with its band, the y-axis at a few times the final band;
4. the instantaneous heading error [mrad]: the raw trace (light), the same filtered with a stated
   filter (:data:`INST_FILTER_S`, a centred moving mean), the oracle's instantaneous prediction, the
   paper's reported values where the scenario is the paper's case; y-axis at the filtered trace's scale.

The bands are the judged ones when ``result`` (result.json's dict) is given: ``bounded + k sigma``
with the timeline check's ``k`` from ``result["thresholds"]["timeline"]``, and the final check as
an error bar at the last row with ``result["thresholds"]["final"][angle]["band_rad"]``. Without
``result`` the oracle's tolerance (``tol``, its stated confidence) is shown and the title carries
no verdict. matplotlib is imported here only.
"""

from __future__ import annotations

import io

import numpy as np

INST_FILTER_S = 10.0
"""Window of the centred moving mean shown over the instantaneous heading, seconds."""

HEADING_VIEW_BANDS = 4.0
"""The heading residual panel spans +/- this many final bands (more only for a residual outside them)."""

_SPEC = (("roll", 1e6, "urad"), ("pitch", 1e6, "urad"))


MAX_LINE_POINTS = 4000
"""A line with more points than this is drawn through its min/max envelope (:func:`envelope`):
about three points per pixel column of an axes 11 in wide at 110 dpi, so the picture is the same;
the paper's 300 s run (3,000 rows) is drawn point for point, an hour's 36,000 rows from 4,000."""


def envelope(t, y, max_points: int = MAX_LINE_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """``(t, y)`` thinned to at most about ``max_points``: the rows in bins of equal count, each bin
    drawn by its minimum and its maximum in time order, so every excursion stays in the picture;
    NaN rows kept (a line breaks there, as before). Short series are returned as they are."""
    t, y = np.asarray(t, float), np.asarray(y, float)
    n = len(y)
    if n <= max_points:
        return t, y
    size = -(-2 * n // max_points)  # rows per bin: two points a bin
    keep = np.zeros(n, bool)
    keep[np.flatnonzero(~np.isfinite(y))] = True  # the gaps
    keep[[0, n - 1]] = True
    filled = np.where(np.isfinite(y), y, np.nan)
    m = (n // size) * size
    blocks = filled[:m].reshape(-1, size)
    ok = np.isfinite(blocks).any(axis=1)
    base = np.arange(len(blocks)) * size
    with np.errstate(invalid="ignore"):
        lo = np.nanargmin(np.where(ok[:, None], blocks, 0.0), axis=1)
        hi = np.nanargmax(np.where(ok[:, None], blocks, 0.0), axis=1)
    keep[(base + lo)[ok]] = True
    keep[(base + hi)[ok]] = True
    if m < n:
        keep[m:] = True  # the last, partial bin as it is
    return t[keep], y[keep]


def _line(ax, t, y, *args, **kwargs):
    """``ax.plot`` through :func:`envelope`."""
    return ax.plot(*envelope(t, y), *args, **kwargs)


def verdict_title(result: dict | None, title: str = "") -> str:
    """``name: PASS`` / ``FAIL: first reason`` / ``INCONCLUSIVE: first reason`` (shortened to one line)."""
    head = title or (f"{result.get('scenario', '')}: alignment errors (estimate minus truth)" if result else
                     "alignment errors (estimate minus truth)")
    if not result:
        return head
    v = str(result.get("verdict", "unjudged")).upper()
    reasons = list(result.get("reasons") or [])
    line = f"verdict {v}"
    if reasons:
        r = str(reasons[0])
        line += ": " + (r if len(r) <= 110 else r[:107] + "...")
        if len(reasons) > 1:
            line += f" (+{len(reasons) - 1} more)"
    elif v == "PASS" and result.get("false_alarm_rate") is not None:
        line += f": every check inside its band (false-alarm rate {result['false_alarm_rate'] * 100:g} %)"
    return f"{head}\n{line}"


def moving_mean(t: np.ndarray, y: np.ndarray, window_s: float) -> np.ndarray:
    """Centred moving mean of ``y`` over ``window_s`` (NaN-aware; rows evenly spaced in ``t``)."""
    y = np.asarray(y, float)
    if len(y) < 2:
        return y.copy()
    dt = float(np.median(np.diff(t)))
    n = min(len(y), max(1, int(round(window_s / dt)) if dt > 0 else 1))
    ok = np.isfinite(y)
    k = np.ones(n)
    s = np.convolve(np.where(ok, y, 0.0), k, mode="same")
    c = np.convolve(ok.astype(float), k, mode="same")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(c > 0, s / c, np.nan)


def _judged(tol, result, a: str, t):
    """(band along the timeline or None, final band or None, k text) for angle ``a``."""
    th = (result or {}).get("thresholds") or {}
    out = {"heading": "heading_avg"}.get(a, a)
    tl = (th.get("timeline") or {}).get(a)
    fin = (th.get("final") or {}).get("heading" if a == "heading_inst" else a)
    band_t = None
    if tol is not None and tl is not None and np.isfinite(tl.get("k", np.nan)):
        from bench.oracle.thresholds import band

        band_t = np.broadcast_to(np.asarray(band(tol, out, float(tl["k"])), float), t.shape)
    elif tol is not None and result is None:  # no verdict: the oracle's tolerance at its stated confidence
        name = {"heading": "heading_avg_rad", "heading_inst": "heading_inst_rad"}.get(a, f"{a}_rad")
        band_t = np.broadcast_to(np.asarray(getattr(tol, name), float), t.shape)
    fin_w = float(fin["band_rad"]) if fin is not None and a != "heading_inst" else None
    ks = []
    if tl is not None:
        ks.append(f"timeline k = {tl['k']:.2f}")
    if fin_w is not None:
        ks.append(f"final k = {fin['k']:.2f}")
    return band_t, fin_w, ", ".join(ks)


def _settled(cols, pred, t):
    t0 = getattr(pred, "t_avg_start_s", None) if pred is not None else None
    if t0 is not None and np.isfinite(t0):
        return t > t0
    ha = np.asarray(cols.get("heading_averaged", np.zeros_like(t)), float) > 0
    return ha if ha.any() else np.ones_like(t, dtype=bool)


def _legend(ax) -> None:
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7.5, borderaxespad=0.0, frameon=False)


def _limits(ax, vals, floor: float) -> None:
    vals = np.asarray(vals, float)
    vals = vals[np.isfinite(vals)]
    if not len(vals):
        return
    lo, hi = float(vals.min()), float(vals.max())  # settled rows only: a failing row stays in view
    pad = max(0.12 * (hi - lo), 0.05 * max(abs(lo), abs(hi)), floor)
    ax.set_ylim(lo - pad, hi + pad)


PNG_COMPRESS_LEVEL = 3
"""zlib level of plot.png: lossless at any level; 3 encodes in about half the time of the default 6
for a file about 6 % larger."""


def draw_run(cols: dict, pred=None, tol=None, *, result: dict | None = None, title: str = "",
             marks: dict | None = None, dpi: int = 110) -> bytes:
    """The run's figure as PNG bytes (see the module docstring for the panels)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = figure(cols, pred, tol, result=result, title=title, marks=marks)
    try:
        return png_tight(fig, dpi)
    finally:
        plt.close(fig)


def png_tight(fig, dpi: int) -> bytes:
    """``fig.savefig(format="png", dpi=dpi, bbox_inches="tight")``, pixel for pixel, with one layout pass fewer.

    savefig's "tight" first draws the whole figure with rendering switched off, to place what a
    draw places, then takes the tight extent and draws again. :func:`figure` has already laid the
    figure out (``tight_layout``), so the extent is taken at once, the figure moved onto it as
    savefig moves it (matplotlib's own ``adjust_bbox``) and drawn once on its Agg canvas
    (tests/bench/test_report_plot.py compares the pixels with savefig's).
    """
    try:
        from matplotlib import _tight_bbox
    except ImportError:  # another matplotlib: its own savefig
        buf = io.BytesIO()
        fig.savefig(buf, dpi=dpi, format="png", bbox_inches="tight", pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})
        return buf.getvalue()
    from matplotlib import rcParams
    from matplotlib.image import imsave

    fig.set_dpi(dpi)
    renderer = fig.canvas.get_renderer()
    bbox = fig.get_tightbbox(renderer).padded(rcParams["savefig.pad_inches"])
    restore = _tight_bbox.adjust_bbox(fig, bbox, renderer, None)
    try:
        fig.canvas.draw()
        img = np.asarray(fig.canvas.get_renderer().buffer_rgba()).copy()
    finally:
        restore()
    buf = io.BytesIO()
    imsave(buf, img, format="png", dpi=dpi, pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})
    return buf.getvalue()


def figure(cols: dict, pred=None, tol=None, *, result: dict | None = None, title: str = "", marks: dict | None = None):
    """The matplotlib figure itself (tests look at its axes, limits and legends); the caller closes it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.asarray(cols["t_s"], float)
    settled = _settled(cols, pred, t)
    fig, axes = plt.subplots(4, 1, figsize=(11, 11.5), sharex=True)

    def pv(name):
        return np.broadcast_to(np.asarray(getattr(pred, name), float), t.shape)

    for ax, (a, scale, unit) in zip(axes[:2], _SPEC):
        e = np.asarray(cols[f"{a}_err_rad"], float) * scale
        _line(ax, t, e, color="C0", lw=1.3, label="DUT (published)", zorder=3)
        view = [e[settled & np.isfinite(e)]]
        if pred is not None:
            p = pv(f"{a}_err_rad") * scale
            _line(ax, t, p, color="C3", lw=1.0, label="oracle prediction", zorder=2)
            view.append(p[settled])
            band_t, fin_w, ks = _judged(tol, result, a, t)
            if band_t is not None:
                w = band_t * scale
                m = settled if result is not None else np.ones_like(settled)
                ax.fill_between(t[m], (p - w)[m], (p + w)[m], color="C3", alpha=0.18, lw=0,
                                label=("judged band" + (f" ({ks})" if ks else "")) if result is not None
                                else "tolerance band (oracle)")
            if fin_w is not None:
                ax.errorbar([t[-1]], [p[-1]], yerr=[fin_w * scale], color="k", capsize=4, lw=1.2, zorder=4,
                            label=f"final check: band +/- {fin_w * scale:.3g} {unit}")
                view.append(np.array([p[-1] - fin_w * scale, p[-1] + fin_w * scale]))  # the band in view
        if marks and a in marks:
            mt, mv = zip(*marks[a])
            ax.plot(mt, np.array(mv) * scale, "k^", ms=6, label="paper (reported)", zorder=5)
            view.append(np.array(mv) * scale)
        ax.set_ylabel(f"{a} error [{unit}]")
        _limits(ax, np.concatenate(view), 1e-3)
    _heading_residual(axes[2], cols, pred, tol, result, t, settled)
    _heading_inst(axes[3], cols, pred, tol, result, t, settled, marks)
    for ax in axes:
        ax.grid(True, alpha=0.3)
        _legend(ax)
    axes[-1].set_xlabel("time since IMU power-on [s]")
    fig.suptitle(verdict_title(result, title), fontsize=10.5,
                 color={"pass": "#1a7f37", "fail": "#b42318", "inconclusive": "#9a6700"}.get(
                     str((result or {}).get("verdict")), "black"))
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return fig


def _heading_residual(ax, cols, pred, tol, result, t, settled) -> None:
    scale = 1e3
    e = np.asarray(cols["heading_err_rad"], float)
    ax.set_ylabel("published heading\nminus oracle [mrad]")
    if pred is None:
        _line(ax, t, e * scale, color="C0", lw=1.3, label="DUT published heading error (no prediction)")
        _limits(ax, (e * scale)[settled], 1e-3)
        return
    p = np.broadcast_to(np.asarray(pred.heading_err_rad, float), t.shape)
    d = np.angle(np.exp(1j * (e - p)))  # wrapped to (-pi, pi], as judged
    band_t, fin_w, ks = _judged(tol, result, "heading", t)
    m = settled
    if band_t is not None:
        ax.fill_between(t[m], -band_t[m] * scale, band_t[m] * scale, color="C3", alpha=0.18, lw=0,
                        label=("judged band" + (f" ({ks})" if ks else "")) if result is not None
                        else "tolerance band (oracle)")
    ax.axhline(0.0, color="C3", lw=1.0, label="oracle prediction (zero residual)")
    _line(ax, t[m], d[m] * scale, color="C0", lw=1.3, label="DUT published (averaged, eq 22) minus oracle", zorder=3)
    if fin_w is not None:
        ax.errorbar([t[-1]], [0.0], yerr=[fin_w * scale], color="k", capsize=4, lw=1.2, zorder=4,
                    label=f"final check: band +/- {fin_w * scale:.3g} mrad")
    ref = fin_w if fin_w is not None else (float(band_t[-1]) if band_t is not None else None)
    if ref is not None and np.isfinite(ref) and ref > 0:
        half = HEADING_VIEW_BANDS * ref
        last = d[m][np.isfinite(d[m])]
        if len(last) and abs(last[-1]) > 0.9 * half:  # a final residual outside the view: widen to show it
            half = 1.15 * abs(last[-1])
        ax.set_ylim(-half * scale, half * scale)
        early = m & np.isfinite(d) & (np.abs(d) > half)
        note = f"; off this scale until t = {t[early][-1]:.1f} s (the band is wider early on)" if early.any() else ""
        ax.set_title(f"the published heading as judged: y-axis +/- {half / ref:.3g} final bands{note}",
                     loc="left", fontsize=8, color="0.3")
    else:
        _limits(ax, d[m] * scale, 1e-3)


def _heading_inst(ax, cols, pred, tol, result, t, settled, marks) -> None:
    scale = 1e3
    e = np.asarray(cols["heading_inst_err_rad"], float) * scale
    window = INST_FILTER_S
    if settled.sum() > 1:  # a short run: a tenth of its settled span
        window = min(window, max((t[settled][-1] - t[settled][0]) / 10.0, float(np.median(np.diff(t)))))
    f = moving_mean(t, e, window)
    _line(ax, t, e, color="0.65", lw=0.4, alpha=0.35, label="DUT instantaneous (control rates), raw", zorder=1)
    _line(ax, t, f, color="C2", lw=1.3, label=f"DUT instantaneous, {window:.3g} s centred moving mean", zorder=3)
    later = settled & (t >= t[settled][0] + window / 2) if settled.any() else settled
    if later.any():  # the filter's own start-up (half a window) stays out of the scale
        settled = later
    view = [f[settled]]
    if pred is not None:
        p = np.broadcast_to(np.asarray(pred.heading_inst_err_rad, float), t.shape) * scale
        _line(ax, t, p, color="C1", lw=1.0, label="oracle instantaneous", zorder=2)
        view.append(p[settled])
        band_t, _, ks = _judged(tol, result, "heading_inst", t)
        if band_t is not None and result is not None:
            ax.set_title(f"not published; judged on the raw rows ({ks}): band +/- {band_t[-1] * scale:.3g} mrad at the "
                         f"end; green: the raw rows filtered for reading only", loc="left", fontsize=8, color="0.3")
    if marks and "heading" in marks:
        mt, mv = zip(*marks["heading"])
        ax.plot(mt, np.array(mv) * scale, "k^", ms=6, label="paper (reported)", zorder=5)
        view.append(np.array(mv) * scale)
    ax.set_ylabel("instantaneous\nheading error [mrad]")
    _limits(ax, np.concatenate(view), 1e-3)
