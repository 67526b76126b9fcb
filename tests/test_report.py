"""``rths report`` through :func:`rths.cli.main`: files, self-contained HTML, table numbers."""

from __future__ import annotations

import base64
import json
import math
import re

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from rths import stats
from rths.cli import main
from rths.report import probe_columns, table4

FAST = ["--resamples", "200"]
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _two_scale_results() -> pd.DataFrame:
    """Synthetic results at ground-motion scales 1 and 2 with probe columns at 2 and 5 ms."""
    kw = dict(presets=("p1", "p2"), ductility_slope=-0.3, censor_at_s=0.05)
    a = stats.make_synthetic_results(seed=1, **kw)
    b = stats.make_synthetic_results(seed=2, **kw)
    b["scale"] = 2.0
    b["ductility"] *= 2.0  # larger motions, larger ductility demands
    b["task_id"] = b["task_id"] + "s2"
    df = pd.concat([a, b], ignore_index=True)
    rng = np.random.default_rng(3)
    for d_ms in (2, 5):
        df[f"max_error_pct_at_{d_ms}ms"] = 2.0 * d_ms * df["scale"] * rng.uniform(0.5, 1.5, len(df))
        # the delayed run's ductility: a little above the exact run's, more at 5 ms
        df[f"ductility_at_{d_ms}ms"] = df["ductility"] * (
            1.0 + 0.02 * d_ms * rng.uniform(size=len(df))
        )
    return df


@pytest.fixture
def study(tmp_path):
    d = tmp_path / "study"
    d.mkdir()
    _two_scale_results().to_parquet(d / "results.parquet")
    return d


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    # Fitted once for the module: the bootstrap and GoF of 9 groups dominate the
    # run time, and the tests only read the fits (each rewrites DIR/report).
    d = tmp_path_factory.mktemp("fitted")
    _two_scale_results().to_parquet(d / "results.parquet")
    argv = ["fit", str(d), "--by", "preset", "--ductility-bins", "2,4", *FAST]
    assert main(argv) == 0
    return d


def _fails(capsys, argv, pattern):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert pattern in err, err


def test_report_files_and_self_contained_html(fitted, capsys):
    assert main(["report", str(fitted)]) == 0
    assert "fits.json" in capsys.readouterr().out
    rep = fitted / "report"
    for name in ("report.html", "report.md"):
        assert (rep / name).is_file()
    for t in ("fits", "exceedance", "ductility_regression", "table4"):
        assert (rep / "tables" / f"{t}.csv").is_file()
        tex = (rep / "tables" / f"{t}.tex").read_text()
        assert "\\begin{tabular}" in tex and "\\bottomrule" in tex
    pngs = sorted((rep / "figures").glob("*.png"))
    assert any(p.name.startswith("distribution_") for p in pngs)
    assert (rep / "figures" / "failure_probability.png").is_file()
    assert {"pdf_by_preset.png", "pdf_by_ductility-bin.png"} <= {p.name for p in pngs}
    md = (rep / "report.md").read_text()
    for ref in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md):
        assert (rep / ref).read_bytes().startswith(PNG_SIGNATURE)

    text = (rep / "report.html").read_text()
    assert 'src="http' not in text and "<link" not in text.lower()
    assert "<script" not in text.lower()
    srcs = re.findall(r'src="([^"]*)"', text)
    assert srcs and all(s.startswith("data:") for s in srcs)
    imgs = re.findall(r"<img\b[^>]*>", text)
    assert len(imgs) == len(pngs)  # the HTML embeds the figures the Markdown links
    for tag in imgs:
        m = re.search(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', tag)
        assert m, tag[:80]
        assert base64.b64decode(m.group(1), validate=True).startswith(PNG_SIGNATURE)


def test_tables_match_fits_json(fitted, capsys):
    assert main(["report", str(fitted), "--format", "csv"]) == 0
    doc = json.loads((fitted / "fits.json").read_text())
    fits = pd.read_csv(fitted / "report" / "tables" / "fits.csv")
    assert list(fits.columns) == [
        "group",
        "preset",
        "ductility_bin",
        "n",
        "n_censored",
        "n_clusters",
        "mu",
        "sigma",
        "median_ms",
        "median_ci_low_ms",
        "median_ci_high_ms",
        "gof_pvalue",
    ]
    assert len(fits) == len(doc["groups"])
    for (_, row), g in zip(fits.iterrows(), doc["groups"], strict=True):
        assert row["n"] == g["n"] and row["n_censored"] == g["n_censored"]
        assert row["mu"] == pytest.approx(g["mu"], rel=1e-13)
        assert row["sigma"] == pytest.approx(g["sigma"], rel=1e-13)
        assert row["median_ms"] == pytest.approx(g["median_s"] * 1e3, rel=1e-13)
        assert row["median_ci_low_ms"] == pytest.approx(g["ci"]["median_s"][0] * 1e3, rel=1e-13)
        assert row["median_ci_high_ms"] == pytest.approx(g["ci"]["median_s"][1] * 1e3, rel=1e-13)
        if g["gof"]:
            assert row["gof_pvalue"] == pytest.approx(g["gof"]["pvalue"], rel=1e-13)
        else:
            assert math.isnan(row["gof_pvalue"])
        assert (row["preset"] if isinstance(row["preset"], str) else None) == g["group"].get(
            "preset"
        )

    exc = pd.read_csv(fitted / "report" / "tables" / "exceedance.csv")
    keys = ["p_exceed_1ms", "p_exceed_2ms", "p_exceed_4ms", "p_exceed_8ms"]
    assert [f"{k}{end}" for k in keys for end in ("", "_lo", "_hi")] == [
        c for c in exc.columns if c.startswith("p_exceed_")
    ]
    for (_, row), g in zip(exc.iterrows(), doc["groups"], strict=True):
        for k, d in zip(keys, (1e-3, 2e-3, 4e-3, 8e-3), strict=True):
            want = sps.norm.cdf((math.log(d) - g["mu"]) / g["sigma"])
            assert row[k] == pytest.approx(want, rel=1e-12, abs=1e-300)
            # bounds: percentiles of Phi over the stored bootstrap replicates
            reps = sps.norm.cdf(
                (math.log(d) - np.asarray(g["replicates"]["mu"]))
                / np.asarray(g["replicates"]["sigma"])
            )
            level = g["ci"]["confidence_level"]
            lo, hi = np.quantile(reps, [(1 - level) / 2, (1 + level) / 2])
            assert row[f"{k}_lo"] == pytest.approx(lo, rel=1e-9, abs=1e-300)
            assert row[f"{k}_hi"] == pytest.approx(hi, rel=1e-9, abs=1e-300)
            assert row[f"{k}_lo"] <= row[k] <= row[f"{k}_hi"]


def test_table4_probabilities_from_regression(fitted, capsys):
    assert main(["report", str(fitted), "--format", "csv"]) == 0
    doc = json.loads((fitted / "fits.json").read_text())
    reg = doc["ductility_regression"]
    df = pd.read_parquet(fitted / "results.parquet")
    t4 = pd.read_csv(fitted / "report" / "tables" / "table4.csv")
    assert list(t4.columns) == ["delay_ms", "quantity", "scale_1", "scale_2"]
    assert list(t4["delay_ms"]) == [2, 2, 2, 5, 5, 5]
    assert list(t4["quantity"][:3]) == [
        "ductility demand",
        "probability of exceedance",
        "MAX error [%]",
    ]
    b0, b1 = reg["coefficients"]["intercept"], reg["coefficients"]["ln_ductility"]
    for s in (1.0, 2.0):
        sub = df[df["scale"] == s]
        col = f"scale_{s:g}"
        for d_ms in (2, 5):
            # the seed's way: the ductility observed in the run with that delay
            D = float(sub[f"ductility_at_{d_ms}ms"].median())
            assert D != pytest.approx(float(sub["ductility"].median()), rel=1e-3)
            blk = t4[t4["delay_ms"] == d_ms].set_index("quantity")[col]
            assert blk["ductility demand"] == pytest.approx(D, rel=1e-12)
            want_p = sps.norm.cdf((math.log(d_ms * 1e-3) - (b0 + b1 * math.log(D))) / reg["sigma"])
            assert blk["probability of exceedance"] == pytest.approx(want_p, rel=1e-10)
            want_e = float(sub[f"max_error_pct_at_{d_ms}ms"].median())
            assert blk["MAX error [%]"] == pytest.approx(want_e, rel=1e-12)


def test_table4_cell_is_what_assess_gives_at_the_observed_ductility(fitted, capsys):
    """Sec. 7 by hand: `rths assess --delay d --ductility D` gives the Table 4 cell's P."""
    df = pd.read_parquet(fitted / "results.parquet")
    doc = json.loads((fitted / "fits.json").read_text())
    t4 = table4(df, doc, [0.005])
    D = float(t4.loc[t4["quantity"] == "ductility demand", "scale_2"].iloc[0])
    p_cell = float(t4.loc[t4["quantity"] == "probability of exceedance", "scale_2"].iloc[0])
    argv = ["assess", "--fit", str(fitted / "fits.json"), "--delay", "5ms"]
    assert main([*argv, "--ductility", repr(D), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["fit"] == "ductility_regression"
    assert r["probability_of_exceedance"] == pytest.approx(p_cell, rel=1e-12)


def test_table4_falls_back_to_the_exact_runs_ductility():
    """Results without delayed-run ductility columns (older studies) use the exact run's."""
    df = _two_scale_results()
    df = df.drop(columns=[c for c in df.columns if c.startswith("ductility_at_")])
    doc = stats.fit_results(stats.select_usable_rows(df)[0], n_resamples=200, replicates=False)
    t4 = table4(df, doc, [0.002, 0.005])
    assert t4.attrs["ductility_source"] == "exact run"
    duct = t4[t4["quantity"] == "ductility demand"]
    want = float(df.loc[df["scale"] == 2.0, "ductility"].median())
    np.testing.assert_allclose(duct["scale_2"], [want, want], rtol=1e-12)
    with_delayed = table4(_two_scale_results(), doc, [0.002, 0.005])
    assert with_delayed.attrs["ductility_source"] == "delayed run"


def test_table4_without_regression_uses_pooled_group():
    df = _two_scale_results()
    doc = stats.fit_results(
        stats.select_usable_rows(df)[0], n_resamples=200, regression=None, replicates=False
    )
    t4 = table4(df, doc, [0.002, 0.003])
    pooled = doc["groups"][0]
    p = t4[t4["quantity"] == "probability of exceedance"]
    want = sps.norm.cdf((np.log([0.002, 0.003]) - pooled["mu"]) / pooled["sigma"])
    np.testing.assert_allclose(p["scale_1"], want, rtol=1e-12)
    np.testing.assert_allclose(p["scale_2"], want, rtol=1e-12)
    assert t4.attrs["p_source"] == "pooled group"
    # 3 ms has no probe column: no MAX error, but the probability is still there.
    assert t4[(t4["delay_ms"] == 3) & (t4["quantity"] == "MAX error [%]")]["scale_1"].isna().all()
    assert probe_columns(["max_error_pct_at_2p5ms", "x"]) == {0.0025: "max_error_pct_at_2p5ms"}


def test_report_fits_on_the_fly_and_by(study, capsys):
    assert main(["report", str(study), "--by", "preset", "--format", "html,csv", *FAST]) == 0
    out = capsys.readouterr().out
    assert "fitted on the fly" in out
    rep = study / "report"
    assert (rep / "fits.json").is_file() and (rep / "report.html").is_file()
    assert not (rep / "report.md").exists() and not list(rep.glob("tables/*.tex"))
    fits = pd.read_csv(rep / "tables" / "fits.csv")
    assert list(fits["group"]) == ["(all)", "preset=p1", "preset=p2"]
    doc = json.loads((rep / "fits.json").read_text())
    np.testing.assert_allclose(fits["mu"], [g["mu"] for g in doc["groups"]], rtol=1e-13)


def test_single_scale_has_no_table4(tmp_path, capsys):
    d = tmp_path / "one"
    d.mkdir()
    stats.make_synthetic_results(seed=4).to_parquet(d / "results.parquet")
    assert main(["report", str(d), "--format", "md", *FAST]) == 0
    assert "no per-scale table" in capsys.readouterr().out
    assert "Ductility demand, probability" not in (d / "report" / "report.md").read_text()


def test_bad_input(tmp_path, study, capsys):
    _fails(capsys, ["report", str(tmp_path / "nope")], "study directory not found")
    empty = tmp_path / "empty"
    empty.mkdir()
    _fails(capsys, ["report", str(empty)], "results file not found")
    nodelay = tmp_path / "nodelay"
    nodelay.mkdir()
    stats.make_synthetic_results().drop(columns=["critical_delay_s"]).to_parquet(
        nodelay / "results.parquet"
    )
    _fails(capsys, ["report", str(nodelay)], "missing column(s) critical_delay_s")
    nan = tmp_path / "nan"
    nan.mkdir()
    stats.make_synthetic_results().assign(critical_delay_s=math.nan).to_parquet(
        nan / "results.parquet"
    )
    _fails(capsys, ["report", str(nan)], "no usable critical delays")
    _fails(capsys, ["report", str(study), "--by", "colour"], "cannot group by 'colour'")
    _fails(capsys, ["report", str(study), "--format", "pdf"], "unknown report format")
    _fails(capsys, ["report", str(study), "--fit", str(tmp_path / "x.json")], "fits file not found")


@pytest.mark.fmu
def test_report_of_a_real_study_redraws_an_example_run(tmp_path):
    """Figs. 1, 2 and 6 come from re-running the task nearest the median critical delay."""
    study = tmp_path / "tiny.toml"
    study.write_text(
        'motions = ["farfield/2"]\nfrequencies = [1.0]\npresets = ["none"]\n'
        "strength_ratios = [4.0]\n"
    )
    out = tmp_path / "run"
    assert main(["study", str(study), "--out", str(out), "--workers", "1", "--no-progress"]) == 0
    assert main(["report", str(out), "--format", "md,html", "--resamples", "200"]) == 0
    figures = out / "report" / "figures"
    assert (figures / "example_run.png").stat().st_size > 20_000
    assert (figures / "example_max_error_vs_delay.png").stat().st_size > 10_000
    md = (out / "report" / "report.md").read_text()
    assert "figures/example_run.png" in md
    caption = next(line for line in md.splitlines() if "Example task nearest" in line)
    # the example is re-run at its critical delay: its MAX error is the 10 % target
    assert "MAX error 10.0 %" in caption
    # named as an engineer names it: the record by event, station and component, the structure
    assert "Northridge 1994, Canyon Country-WLC, component" in caption
    assert "f = 1 Hz, damping 2 %, none (no degradation)" in caption


@pytest.mark.fmu
def test_the_example_run_of_a_study_with_params_and_mass_is_its_task(tmp_path):
    """The re-run behind Figs. 1, 2 and 6 is the task of the results: overrides and mass included."""
    study = tmp_path / "pm.toml"
    study.write_text(
        'motions = ["farfield/2"]\nfrequencies = [1.0]\npresets = ["none"]\n'
        "strength_ratios = [4.0]\nparams = {alpha = 0.5}\nmass = 2.0\n"
    )
    out = tmp_path / "run"
    assert main(["study", str(study), "--out", str(out), "--workers", "1", "--no-progress"]) == 0
    rows = pd.read_parquet(out / "results.parquet")
    assert main(["report", str(out), "--format", "md", "--resamples", "200"]) == 0
    md = (out / "report" / "report.md").read_text()
    caption = next(line for line in md.splitlines() if "Example task nearest" in line)
    delay_ms = float(re.search(r"actuator delay ([0-9.]+) ms", caption).group(1))
    (row,) = [
        r for _, r in rows.iterrows() if f"{r['critical_delay_s'] * 1e3:.3g}" == f"{delay_ms:g}"
    ]
    # at the task's critical delay the re-run has the task's MAX error, not another model's
    max_error = float(re.search(r"MAX error ([0-9.]+) %", caption).group(1))
    assert f"{max_error:.1f}" == f"{row['max_error_at_critical_pct']:.1f}"
