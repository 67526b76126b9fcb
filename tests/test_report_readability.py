"""Reports a structural engineer can read without the code (issue 12, "Reports").

One test per class of problem: group order, names with units in headers and
figures, number formatting, one title per report, the LaTeX tables of
``rths reproduce``'s reports, legends clear of the data, Q-Q tick labels, and
the width of the Markdown tables ``rths reproduce`` writes.
"""

from __future__ import annotations

import inspect
import math
import re

import numpy as np
import pandas as pd
import pytest

from rths import stats
from rths.paper import experiments, reproduce, table4runs
from rths.report import build as report_build
from rths.report import build_report, distributions, exceedance_table, fit_table, labels
from rths.report import examples as report_examples

BINS = [1.0, 2.0, 4.0, 8.0]
READING_ORDER = ["<1", "[1, 2)", "[2, 4)", "[4, 8)", ">=8"]


def _results() -> pd.DataFrame:
    # ductility demands lognormal around 2.5: every bin of BINS is populated
    return stats.make_synthetic_results(
        n_records=30, frequencies=(1.0, 2.5), presets=("none", "stiffness-significant"), seed=5
    )


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """A study directory with fits by natural frequency x ductility bin (fitted once)."""
    d = tmp_path_factory.mktemp("readable") / "my-study"
    d.mkdir()
    rows = _results()
    rows.to_parquet(d / "results.parquet")
    doc = stats.fit_results(
        stats.select_usable_rows(rows)[0],
        by=["natural_frequency"],
        ductility_bins=BINS,
        n_resamples=100,
        regression="ductility",
    )
    stats.write_fits(doc, d / "fits.json")
    return d


@pytest.fixture()
def drawn(monkeypatch):
    """Every figure build_report renders, as matplotlib Figure objects."""
    figs = []
    original = distributions.figure_png

    def keep(fig, *a, **k):
        figs.append(fig)
        return original(fig, *a, dpi=40)

    # where build_report's modules call it (they import it by name)
    for module in (report_build, report_examples):
        monkeypatch.setattr(module, "figure_png", keep)
    return figs


def _bins_in(seq) -> list[str]:
    return [v for v in seq if isinstance(v, str) and v in READING_ORDER]


# --------------------------------------------------------------------------- #
# Order of groups
# --------------------------------------------------------------------------- #
def test_ductility_bins_are_listed_in_reading_order_everywhere(study, tmp_path):
    doc = stats.read_fits(study / "fits.json")
    # the fits document itself (fit_results) ...
    for f in (1.0, 2.5):
        per_f = [
            g["group"]["ductility_bin"]
            for g in doc["groups"]
            if g["group"].get("natural_frequency") == f and "ductility_bin" in g["group"]
        ]
        assert per_f == sorted(per_f, key=READING_ORDER.index) and len(per_f) >= 4
    # ... the tables of a report, even from a document listing the bins as text sorts them ...
    shuffled = {**doc, "groups": sorted(doc["groups"], key=lambda g: str(g["group"]))}
    shown = _bins_in(g["group"].get("ductility_bin") for g in shuffled["groups"])
    assert shown != sorted(shown, key=READING_ORDER.index)
    t = fit_table(shuffled)
    at_1hz = t.data[t.data["_has_ductility_bin"] & (t.data["natural_frequency"] == 1.0)]
    assert list(at_1hz["ductility_bin"]) == sorted(at_1hz["ductility_bin"], key=READING_ORDER.index)
    # ... and the numbers of reproduction.json
    pooled_bins = [
        {**g, "group": {"ductility_bin": g["group"]["ductility_bin"]}}
        for g in shuffled["groups"]
        if g["group"].get("natural_frequency") == 1.0 and "ductility_bin" in g["group"]
    ]
    assert list(experiments._groups({"groups": pooled_bins}, "ductility_bin")) == sorted(
        (g["group"]["ductility_bin"] for g in pooled_bins), key=READING_ORDER.index
    )
    # the shared key itself: bins by their lower edge, numbers by value, text after numbers
    key = stats.group_sort_key
    assert sorted([">=8", "[2, 4)", "<1", "[1, 2)"], key=lambda v: key("ductility_bin", v)) == [
        "<1",
        "[1, 2)",
        "[2, 4)",
        ">=8",
    ]
    assert sorted([10.0, 2.5, 1.0], key=lambda v: key("natural_frequency", v)) == [1.0, 2.5, 10.0]
    presets = ["stiffness-significant", "stiffness-slight", "none", "stiffness-moderate"]
    assert sorted(presets, key=lambda v: key("preset", v)) == [
        "none",
        "stiffness-slight",
        "stiffness-moderate",
        "stiffness-significant",
    ]


def test_comparison_figure_lists_bins_in_reading_order(study, drawn):
    build_report(study, formats="md")
    fig = next(f for f in drawn if "by ductility demand" in f.axes[0].get_title())
    texts = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert [t.split(":")[0] for t in texts] == [
        "ductility demand < 1",
        "ductility demand 1–2",
        "ductility demand 2–4",
        "ductility demand 4–8",
        "ductility demand ≥ 8",
    ]


# --------------------------------------------------------------------------- #
# Names with units
# --------------------------------------------------------------------------- #
def test_table_headers_and_group_names_are_readable_with_units(study):
    rep = build_report(study, formats="md,latex")
    md = (rep.out_dir / "report.md").read_text()
    header_rows = [line for line in md.splitlines() if line.startswith("| ") and "---" not in line]
    heads = [line for line in header_rows if " n " in line or "μ" in line]
    assert heads
    for h in heads:
        assert "natural_frequency" not in h and "ductility_bin" not in h
    assert "| natural frequency f [Hz] | ductility demand D [-] |" in md
    # a group row: values in the header's units, bins as ranges
    assert re.search(r"\| 2\.5 \| 2–4 \|", md)
    tex = (rep.out_dir / "tables" / "fits.tex").read_text()
    assert "natural frequency f [Hz]" in tex and "natural\\_frequency" not in tex
    # the labels of the one place that names columns
    assert labels.column_label("natural_frequency") == "natural frequency f [Hz]"
    assert labels.value_label("natural_frequency", 1.0) == "f = 1 Hz"
    assert labels.value_label("damping_ratio", 0.02) == "damping 2 %"
    assert labels.value_label("ductility_bin", "[2, 4)") == "ductility demand 2–4"
    assert labels.value_label("preset", "stiffness-significant") == "stiffness-significant"
    assert labels.group_label({}) == "all runs"
    assert labels.group_label({"natural_frequency": 2.5, "ductility_bin": ">=8"}) == (
        "f = 2.5 Hz, ductility demand ≥ 8"
    )


def test_figure_titles_and_legends_have_names_and_units(study, drawn):
    build_report(study, formats="md")
    titles = [f.get_suptitle() or f.axes[0].get_title() for f in drawn]
    assert titles and all("my-study" in t for t in titles)
    assert any("f = 2.5 Hz, ductility demand 4–8" in t for t in titles)
    raw = re.compile(r"natural_frequency|ductility_bin|=>=|\bgroup\b")
    for f in drawn:
        texts = [f.get_suptitle()] + [ax.get_title() for ax in f.axes]
        for ax in f.axes:
            if ax.get_legend() is not None:
                texts += [t.get_text() for t in ax.get_legend().get_texts()]
        for t in texts:
            assert not raw.search(t), t
    freq = next(f for f in drawn if "by natural frequency" in f.axes[0].get_title())
    legend = [t.get_text() for t in freq.axes[0].get_legend().get_texts()]
    assert legend[0].startswith("f = 1 Hz:") and legend[1].startswith("f = 2.5 Hz:")


def test_a_record_is_named_by_event_station_and_component():
    meta = {
        "event": "Northridge",
        "year": 1994,
        "station": "Canyon Country-WLC",
        "component": "LOS000",
    }
    assert labels.motion_label(meta, "farfield/2/a") == (
        "Northridge 1994, Canyon Country-WLC, component LOS000 (farfield/2/a)"
    )
    assert labels.motion_label({}, "my/record.AT2") == "my/record.AT2"


# --------------------------------------------------------------------------- #
# Numbers
# --------------------------------------------------------------------------- #
def test_one_format_for_probabilities_and_values():
    p = labels.format_probability
    assert p(3.17e-235) == p(0.0) == p(4e-5) == "< 0.0001"
    assert p(1.0) == p(1.0 - 1e-9) == "> 0.9999"
    assert p(0.5) == "0.5000" and p(0.01234) == "0.0123"
    assert p(math.nan) == p(None) == "–"
    v = labels.format_value
    assert v(1332.4) == "1332" and v(0.034512) == "0.0345" and v(2.5) == "2.5" and v(-8.2) == "-8.2"
    assert v(math.inf) == "–" and v(0) == "0"


def test_no_scientific_notation_beside_fixed_probabilities(study):
    doc = stats.read_fits(study / "fits.json")
    g0 = doc["groups"][0]
    # a group whose law makes P(d = 1 ms) underflow (3e-235 and friends)
    tiny = {**g0, "mu": math.log(0.5), "sigma": 0.2, "replicates": None, "ci": None}
    doc = {**doc, "groups": [g0, tiny]}
    t = exceedance_table(doc, [0.001, 0.004])
    cells = [c for row in t.cells() for c in row]
    assert not any(re.search(r"\de[-+]?\d", c) for c in cells), cells
    assert "< 0.0001" in cells
    p_cells = [c for row in t.cells() for c in row[-2:]]
    for c in p_cells:
        for part in re.findall(r"[<>]? ?[0-9.]+", c):
            assert re.fullmatch(r"(< 0\.0001|> 0\.9999|0\.\d{4})", part.strip()), c


# --------------------------------------------------------------------------- #
# One title per report; LaTeX tables from rths reproduce
# --------------------------------------------------------------------------- #
def _html_title(path) -> str:
    m = re.search(r"<title>(.*?)</title>", path.read_text())
    assert m
    return m.group(1)


def test_every_report_has_its_own_html_title(tmp_path):
    titles = []
    for name, by in (("study-a", ["preset"]), ("study-b", ["preset"]), ("study-b", [])):
        d = tmp_path / name
        d.mkdir(exist_ok=True)
        rows = stats.make_synthetic_results(presets=("none", "strength-slight"), seed=1)
        rows.to_parquet(d / "results.parquet")
        rep = build_report(d, formats="html", by=by, n_resamples=50)
        titles.append(_html_title(rep.out_dir / "report.html"))
    assert len(set(titles)) == 3, titles
    assert "study-a" in titles[0] and "Bouc-Wen specimen" in titles[0]
    assert "study-b" in titles[2] and "pooled" in titles[2]


def test_reproduce_reports_write_the_latex_tables_rths_report_writes(study, tmp_path):
    formats = inspect.signature(reproduce.reproduce).parameters["report_formats"].default
    rep = build_report(study, formats=formats)
    tex = sorted(p.name for p in (rep.out_dir / "tables").glob("*.tex"))
    csv = sorted(p.name[:-4] for p in (rep.out_dir / "tables").glob("*.csv"))
    assert tex and tex == [f"{c}.tex" for c in csv]
    assert "\\begin{tabular}" in (rep.out_dir / "tables" / "fits.tex").read_text()
    for name in tex:  # plain pdflatex: every readable label (ζ, ≥, τc, –) is escaped
        text = (rep.out_dir / "tables" / name).read_text(encoding="utf-8")
        assert text.isascii(), (name, sorted({c for c in text if not c.isascii()}))


# --------------------------------------------------------------------------- #
# Figures: legends, Q-Q ticks
# --------------------------------------------------------------------------- #
def _overlap(a, b) -> bool:
    return a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1


@pytest.mark.parametrize("mode", ["left", "right"])
def test_distribution_legend_does_not_cover_the_tallest_bar(mode):
    rng = np.random.default_rng(2)
    if mode == "left":
        tau = np.exp(np.log(0.002) + 0.6 * rng.standard_normal(200))
    else:  # most delays near the top of the range: the tallest bar is on the right
        tau = 0.010 - 0.008 * rng.beta(1.0, 6.0, 200)
    cens = np.zeros(tau.size, bool)
    mu, sigma = stats.fit_lognormal(tau, cens)
    fig = distributions.distribution_figure(tau, cens, mu, sigma, title="t")
    distributions.figure_png(fig, dpi=50)  # lays the figure out
    renderer = fig.canvas.get_renderer()
    for ax in fig.axes:
        legend = ax.get_legend()
        box = legend.get_window_extent(renderer)
        bars = [p for p in ax.patches if p.get_height() > 0]
        if bars:
            tallest = max(bars, key=lambda p: p.get_height())
            assert not _overlap(box, tallest.get_window_extent(renderer)), mode
        for line in ax.get_lines():  # nor the fitted pdf's peak or the Q-Q points
            xy = ax.transData.transform(np.column_stack(line.get_data()))
            if len(xy) > 30:
                xy = xy[[int(np.argmax(xy[:, 1]))]]
            inside = [box.contains(x, y) for x, y in xy]
            assert not any(inside), (mode, line.get_label())


def test_comparison_legend_is_outside_the_curves():
    curves = [
        (labels.value_label("natural_frequency", f), math.log(0.002 * f), 0.4) for f in (1, 2, 3)
    ]
    fig = distributions.pdf_comparison_figure(curves, title="t")
    distributions.figure_png(fig, dpi=50)
    r = fig.canvas.get_renderer()
    ax = fig.axes[0]
    assert not _overlap(ax.get_legend().get_window_extent(r), ax.get_window_extent(r))


@pytest.mark.parametrize("lo_ms, hi_ms", [(3.0, 6.0), (0.9, 1.3), (0.05, 40.0), (2.0, 2.2)])
def test_qq_log_axes_have_at_least_three_tick_labels(lo_ms, hi_ms):
    rng = np.random.default_rng(0)
    tau = np.exp(rng.uniform(math.log(lo_ms), math.log(hi_ms), 25)) / 1e3
    cens = np.zeros(tau.size, bool)
    mu, sigma = stats.fit_lognormal(tau, cens)
    fig = distributions.distribution_figure(tau, cens, mu, sigma)
    distributions.figure_png(fig, dpi=50)
    qq = fig.axes[1]
    assert qq.get_xscale() == "log"
    for axis, lim in ((qq.xaxis, qq.get_xlim()), (qq.yaxis, qq.get_ylim())):
        shown = [
            t.get_text()
            for t, v in zip(axis.get_ticklabels(), axis.get_ticklocs(), strict=True)
            if lim[0] <= v <= lim[1] and t.get_text()
        ]
        assert len(shown) >= 3, (lo_ms, hi_ms, shown)
        assert not any("10^" in s or "$" in s for s in shown)


# --------------------------------------------------------------------------- #
# The Markdown tables of rths reproduce
# --------------------------------------------------------------------------- #
def test_reproduce_markdown_tables_split_per_scale_columns(tmp_path):
    records = [
        {
            "natural frequency [Hz]": f,
            "damping ratio [%]": 2.0,
            "u_y [mm]": 10.0 * f,
            **{f"ductility, scale {s}, no delay": s * 1.1 for s in (1, 2, 3, 4)},
            **{f"stiffness divisor eta at the end, scale {s}": 1.0 + s for s in (1, 2, 3, 4)},
            **{
                f"MAX error [%], scale {s}, {d} ms": s * d * 1.0e3
                for s in (1, 2, 3, 4)
                for d in (2, 4, 8)
            },
            "doubling exponent": 1.0,
        }
        for f in (1.0, 4.0)
    ]
    table4runs._write_table(
        tmp_path, "scan", records, title="A scan", label_columns=("natural frequency [Hz]",)
    )
    csv = pd.read_csv(tmp_path / "scan.csv")
    assert list(csv.columns) == list(records[0])  # the CSV keeps every column
    md = (tmp_path / "scan.md").read_text()
    assert md.startswith("# A scan\n")
    tables = [
        [line for line in block.splitlines() if line.startswith("|")]
        for block in re.split(r"\n\s*\n", md)
        if block.lstrip().startswith("|")
    ]
    assert len(tables) == 2
    widths = [t[0].count("|") - 1 for t in tables]
    assert max(widths) <= 12, widths
    assert len(tables[1]) == 2 + 2 * 4  # header, rule, a row per case and scale
    assert "MAX error [%] at 8 ms" in tables[1][0]
    assert "1.6e+04" not in md and "16000" in md  # no scientific notation for 4 * 4 ms * 1e3


def test_forces_name_their_mass_and_figures_say_what_r_is():
    """A force axis says the mass it is for; a strength ratio is named, not a bare "R"."""
    from rths.motions import load_motion
    from rths.report.runplots import hysteresis_figure, run_figure
    from rths.simulation.run import Actuator, Specimen, Structure, simulate

    assert labels.value_label("strength_ratio", 8.0) == "strength ratio R = 8"
    assert labels.force_label(2.5) == "restoring force [N], for m = 2.5 kg"
    res = simulate(
        load_motion("farfield/2/b"),
        Structure(2.0, 0.02, 2.5),
        Specimen("none", strength_ratio=4.0),
        Actuator(delay=0.002),
        history=True,
    )
    fig = run_figure(res.history, res.summary, mass_kg=2.5)
    assert fig.axes[1].get_ylabel() == labels.force_label(2.5)
    fig = hysteresis_figure({"none": (res.history, res.summary.yield_displacement)}, mass_kg=2.5)
    assert fig.axes[0].get_ylabel() == labels.force_label(2.5)
