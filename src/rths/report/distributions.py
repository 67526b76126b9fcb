"""Report figures of critical-delay laws, drawn with matplotlib's Agg canvas.

Figures of the seed paper's statistics section (Ryan, Chen & Richardson,
ICASP12 2015):

* :func:`distribution_figure`: histogram of critical delays with the fitted
  lognormal pdf (Figs. 3-4, 7-9) beside its normal Q-Q plot on ``ln tau``
  with the 1:1 line;
* :func:`failure_area_figure`: the fitted pdf with the area left of a delay
  ``d`` shaded, i.e. ``P(tau_c < d) = P(MAX error > target | d)`` (Fig. 5);
* :func:`pdf_comparison_figure`: fitted pdfs of several groups overlaid
  (Figs. 10-12).

As in :mod:`rths.report.runplots`, figures are :class:`matplotlib.figure.Figure`
objects on an Agg canvas, never ``pyplot``, so drawing changes no global state.
Delays are passed in s and drawn in ms. Colours are fixed by role so that all
figures of a report read alike: observations blue, the fitted law red; in
comparisons each group value keeps the colour :func:`group_colors` gives it.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import FixedLocator, FuncFormatter, MaxNLocator, NullFormatter
from scipy import stats as sps

from ..stats import qq_data

__all__ = [
    "FIT_COLOR",
    "OBS_COLOR",
    "distribution_figure",
    "failure_area_figure",
    "figure_png",
    "group_colors",
    "log_ticks",
    "lognormal_pdf_ms",
    "pdf_comparison_figure",
]

#: Colour of observed data (histogram bars, Q-Q points).
OBS_COLOR = "tab:blue"
#: Colour of the fitted lognormal law (pdf, 1:1 line, shaded area).
FIT_COLOR = "tab:red"
_MS = 1e3
#: Head room above the tallest bar or curve, as a fraction of the axes height, so
#: that a legend in the upper part of the axes never covers data (with
#: ``loc="best"`` matplotlib then finds an empty upper corner).
_HEADROOM = 1.45
_PALETTE = (
    "tab:blue",
    "tab:orange",
    "tab:green",
    "tab:purple",
    "tab:brown",
    "tab:pink",
    "tab:olive",
    "tab:cyan",
    "tab:red",
    "tab:gray",
)


def figure_png(fig: Figure, dpi: int = 110) -> bytes:
    """Render ``fig`` to PNG bytes on an Agg canvas."""
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def group_colors(values: Sequence[Any], *, sort: bool = True) -> dict[Any, str]:
    """A colour per distinct value, so a value keeps its colour.

    With ``sort`` (by the text of the value) the assignment does not depend on
    the order in which groups are listed, so ``preset=p1`` has the same colour
    in every figure of a report; ``sort=False`` keeps the given order (for
    values with a natural order of their own, such as ductility bins).
    """
    uniq = list(dict.fromkeys(values))
    if sort:
        uniq.sort(key=lambda v: (str(type(v)), str(v)))
    return {v: _PALETTE[k % len(_PALETTE)] for k, v in enumerate(uniq)}


def lognormal_pdf_ms(x_ms: Any, mu: float, sigma: float) -> np.ndarray:
    """Lognormal pdf of the critical delay per ms, at delays ``x_ms`` [ms].

    ``mu`` and ``sigma`` are for ``ln(tau / 1 s)``; in ms the median is
    ``exp(mu) * 1e3`` and ``sigma`` is unchanged.
    """
    return sps.lognorm.pdf(np.asarray(x_ms, float), s=sigma, scale=math.exp(mu) * _MS)


def _x_range_ms(mu: float, sigma: float, data_ms: np.ndarray | None = None) -> np.ndarray:
    # Up to the 99.5 % quantile (or the data), so the right tail is visible
    # without squeezing the body of the pdf into a corner.
    hi = math.exp(mu + 2.58 * sigma) * _MS
    if data_ms is not None and data_ms.size:
        hi = max(hi, float(np.max(data_ms)) * 1.05)
    return np.linspace(hi / 2000.0, hi, 600)


def _plot_histogram(
    ax: Any, tau_s: np.ndarray, cens: np.ndarray, mu: float, sigma: float, target_pct: float
) -> None:
    t_ms = tau_s * _MS
    unc = t_ms[~cens]
    x = _x_range_ms(mu, sigma, t_ms)
    top = 0.0
    if unc.size:
        bins = np.histogram_bin_edges(unc, bins="auto", range=(0.0, x[-1]))
        if bins.size > 26:  # 'auto' can give needle-thin bars for large n
            bins = np.linspace(0.0, x[-1], 26)
        # Weights make the bars' total area the uncensored fraction, so bars and
        # the fitted pdf (area 1 over all runs) are on the same scale.
        w = np.full(unc.size, 1.0 / (tau_s.size * np.diff(bins).mean()))
        heights, _, _ = ax.hist(
            unc,
            bins=bins,
            weights=w,
            color=OBS_COLOR,
            alpha=0.45,
            edgecolor="white",
            label=f"observed ({unc.size} runs)",
        )
        top = float(np.max(heights))
    pdf = lognormal_pdf_ms(x, mu, sigma)
    top = max(top, float(np.max(pdf)))
    ax.plot(
        x,
        pdf,
        color=FIT_COLOR,
        lw=1.8,
        label=f"lognormal fit: median {math.exp(mu) * _MS:.3g} ms, σ = {sigma:.3f}",
    )
    if cens.any():
        # Censored runs have no value to draw, only a bound: say so in the legend.
        ax.plot(
            [],
            [],
            " ",
            label=f"{int(cens.sum())} censored (> {np.min(t_ms[cens]):.3g} ms), not drawn",
        )
    ax.set_xlim(0.0, x[-1])
    if top > 0:
        ax.set_ylim(0.0, _HEADROOM * top)
    ax.set_xlabel("critical delay τc [ms]")
    ax.set_ylabel("probability density [1/ms]")
    ax.set_title(f"critical delays (MAX error {target_pct:g} %)", fontsize=10)
    ax.grid(alpha=0.3)
    # "best" weighs the bars and the curve: with the head room an upper corner
    # is empty, left or right of the mode, so the tallest bar stays visible.
    ax.legend(fontsize=8, loc="best")


def log_ticks(lo: float, hi: float, min_ticks: int = 4) -> list[float]:
    """Tick positions for a log axis from ``lo`` to ``hi``, at least ``min_ticks`` of them.

    Decades first, then 1-2-5 steps, then every integer multiple of a power of
    ten; an axis narrower than that (a factor below ~2) gets evenly spaced
    round numbers, so a Q-Q plot over 3-6 ms still has labels to read.
    """
    if not (math.isfinite(lo) and math.isfinite(hi)) or not 0 < lo < hi:
        return []
    e0, e1 = math.floor(math.log10(lo)), math.ceil(math.log10(hi))
    for subs in ((1.0,), (1.0, 2.0, 5.0), tuple(float(k) for k in range(1, 10))):
        ticks = [
            m * 10.0**e
            for e in range(e0, e1 + 1)
            for m in subs
            if lo <= m * 10.0**e * (1 + 1e-12) and m * 10.0**e <= hi * (1 + 1e-12)
        ]
        if len(ticks) >= min_ticks:
            return ticks
    ticks = [float(t) for t in MaxNLocator(nbins=min_ticks + 1).tick_values(lo, hi)]
    return [t for t in ticks if lo <= t <= hi]


def _tick_text(v: float, _pos: Any = None) -> str:
    return f"{v:.4g}"


def _plot_qq(ax: Any, tau_s: np.ndarray, cens: np.ndarray, mu: float, sigma: float) -> None:
    q = qq_data(tau_s, cens, mu, sigma)
    theo = np.exp(q["theoretical_ln"]) * _MS
    obs = q["sample_s"] * _MS
    ax.loglog(theo, obs, "o", ms=4, color=OBS_COLOR, alpha=0.8, label="runs (uncensored)")
    lo = float(min(theo.min(), obs.min())) / 1.2
    hi = float(max(theo.max(), obs.max())) * 1.2
    ax.loglog([lo, hi], [lo, hi], color=FIT_COLOR, lw=1.4, label="1:1 (fitted lognormal)")
    ax.set_xlim(lo, hi)
    ax.set_ylim(lo, hi)
    ax.set_aspect("equal", adjustable="box")
    # Matplotlib's default log labels (4x10^0 on every minor tick) collide on a
    # one-decade axis, and a narrow axis gets one or two labels; ticks chosen
    # for the range, in plain numbers of ms, instead.
    ticks = log_ticks(lo, hi)
    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_locator(FixedLocator(ticks))
        axis.set_major_formatter(FuncFormatter(_tick_text))
        axis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("fitted lognormal quantile [ms]")
    ax.set_ylabel("observed critical delay [ms]")
    ax.set_title("normal Q-Q plot of ln τc", fontsize=10)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8, loc="best")


def distribution_figure(
    delays_s: Any,
    censored: Any,
    mu: float,
    sigma: float,
    *,
    target_pct: float = 10.0,
    title: str = "",
) -> Figure:
    """Histogram of critical delays with the fitted pdf, beside the Q-Q plot.

    The histogram (seed Figs. 3-4, 7-9) shows uncensored delays as a density
    per ms whose total area is the uncensored fraction, so it is on the scale
    of the fitted pdf. The Q-Q plot shows each uncensored delay against the
    fitted lognormal quantile at its Kaplan-Meier plotting position
    (:func:`rths.stats.qq_data`), on log axes: points on the 1:1 line agree
    with the fit.

    Parameters
    ----------
    delays_s, censored : array_like
        Critical delays [s] and right-censoring flags of the group's runs.
    mu, sigma : float
        Fitted parameters of ``ln(tau / 1 s)``.
    target_pct : float
        MAX-error target, % (for the title).
    title : str
        Figure title (e.g. the group).
    """
    tau = np.asarray(delays_s, float).ravel()
    cens = np.asarray(censored, bool).ravel()
    fig = Figure(figsize=(11, 4.3), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2, width_ratios=[1.5, 1])
    _plot_histogram(ax1, tau, cens, mu, sigma, target_pct)
    if (~cens).sum() >= 2:
        _plot_qq(ax2, tau, cens, mu, sigma)
    else:
        ax2.set_axis_off()
        ax2.text(0.5, 0.5, "too few uncensored runs for a Q-Q plot", ha="center", va="center")
    if title:
        fig.suptitle(title, fontsize=11)
    return fig


def failure_area_figure(
    mu: float,
    sigma: float,
    delay_s: float,
    *,
    target_pct: float = 10.0,
    title: str = "",
) -> Figure:
    """Fitted pdf with the area left of ``delay_s`` shaded: the failure probability (Fig. 5).

    A run with actuator delay ``d`` misses the target exactly when its critical
    delay is below ``d``, so the shaded area is
    ``P(MAX error > target | d) = Phi((ln d - mu) / sigma)``; its value is
    given in the legend (not on the plot, where it could cover the curve).

    Parameters
    ----------
    mu, sigma : float
        Fitted parameters of ``ln(tau / 1 s)``.
    delay_s : float
        Actuator delay d, s.
    target_pct : float
        MAX-error target, %.
    title : str
        Axes title (e.g. the group).
    """
    d_ms = float(delay_s) * _MS
    x = _x_range_ms(mu, sigma, np.array([d_ms]))
    pdf = lognormal_pdf_ms(x, mu, sigma)
    p = float(sps.norm.cdf((math.log(delay_s) - mu) / sigma))
    fig = Figure(figsize=(7.5, 4.3), layout="constrained")
    ax = fig.subplots()
    ax.plot(
        x, pdf, color=FIT_COLOR, lw=1.8, label=f"fitted pdf (median {math.exp(mu) * _MS:.3g} ms)"
    )
    left = x <= d_ms
    xs = np.append(x[left], d_ms)
    ax.fill_between(
        xs,
        lognormal_pdf_ms(xs, mu, sigma),
        color=FIT_COLOR,
        alpha=0.3,
        label=f"P(MAX error > {target_pct:g} % | d = {d_ms:g} ms) = {p:.3g}",
    )
    ax.axvline(d_ms, color="0.15", ls="--", lw=1.0, label=f"actuator delay d = {d_ms:g} ms")
    ax.set_xlim(0.0, x[-1])
    ax.set_ylim(0.0, _HEADROOM * float(pdf.max()))
    ax.set_xlabel("critical delay τc [ms]")
    ax.set_ylabel("probability density [1/ms]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    ax.set_title(title or "probability of exceeding the target", fontsize=10)
    return fig


def pdf_comparison_figure(
    curves: Sequence[tuple[str, float, float]],
    *,
    colors: Sequence[str] | None = None,
    title: str = "",
) -> Figure:
    """Overlay of fitted lognormal pdfs of several groups (Figs. 10-12).

    Parameters
    ----------
    curves : sequence of (label, mu, sigma)
        One curve per group; ``mu``, ``sigma`` of ``ln(tau / 1 s)``.
    colors : sequence of str, optional
        A colour per curve (default: the palette in order).
    title : str
        Axes title (e.g. the grouping column).
    """
    fig = Figure(figsize=(10, 4.5), layout="constrained")
    ax = fig.subplots()
    if not curves:
        ax.set_axis_off()
        return fig
    hi = max(math.exp(m + 2.58 * s) for _, m, s in curves) * _MS
    x = np.linspace(hi / 2000.0, hi, 600)
    top = 0.0
    for k, (label, m, s) in enumerate(curves):
        c = colors[k] if colors is not None else _PALETTE[k % len(_PALETTE)]
        y = lognormal_pdf_ms(x, m, s)
        top = max(top, float(y.max()))
        ax.plot(
            x, y, color=c, lw=1.7, label=f"{label}: median {math.exp(m) * _MS:.3g} ms, σ {s:.2f}"
        )
        ax.axvline(math.exp(m) * _MS, color=c, ls=":", lw=0.9)
    ax.set_xlim(0.0, hi)
    ax.set_ylim(0.0, 1.12 * top)
    ax.set_xlabel("critical delay τc [ms]")
    ax.set_ylabel("probability density [1/ms]")
    ax.grid(alpha=0.3)
    # Outside the axes, right: one entry per group can be as tall as the axes,
    # and inside it would cover the curves it explains.
    ax.legend(
        fontsize=8,
        loc="upper left",
        bbox_to_anchor=(1.01, 1.0),
        borderaxespad=0.0,
        title="fitted lognormal (dotted: median)",
        title_fontsize=8,
    )
    if title:
        ax.set_title(title, fontsize=10)
    return fig
