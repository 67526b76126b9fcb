"""``rths fit`` and ``rths assess`` through :func:`rths.cli.main`."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from rths import stats
from rths.cli import main

FAST = ["--resamples", "300"]


@pytest.fixture
def study(tmp_path):
    df = stats.make_synthetic_results(
        censor_at_s=0.05, n_errors=2, presets=("p1", "p2"), ductility_slope=-0.3, seed=1
    )
    d = tmp_path / "study"
    d.mkdir()
    df.to_parquet(d / "results.parquet")
    return d


@pytest.fixture
def fitted(study, capsys):
    assert main(["fit", str(study), "--by", "preset", "--ductility-bins", "2", *FAST]) == 0
    capsys.readouterr()
    return study / "fits.json"


def _assess_json(capsys, *args):
    assert main(["assess", *args, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def _fails(capsys, argv, pattern):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert pattern in err, err


def test_fit_writes_document(study, capsys, tmp_path):
    out = tmp_path / "f.json"
    argv = ["fit", str(study), "--by", "preset", "--out", str(out), "--target", "10", *FAST]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "excluded 2 row(s)" in text and "status_not_ok 2" in text
    doc = json.loads(out.read_text())
    assert doc["estimator"] and doc["rths_version"] and doc["source"].endswith("results.parquet")
    assert [g["group"] for g in doc["groups"]] == [{}, {"preset": "p1"}, {"preset": "p2"}]
    g = doc["groups"][0]
    assert g["n"] == 86 and g["n_censored"] == int(g["n_censored"])
    assert set(g["ci"]) >= {"mu", "sigma", "median_s", "confidence_level"}
    assert g["target_pct"] == 10.0
    assert doc["ductility_regression"]["covariates"] == ["ln_ductility"]


def test_assess_delay_json(fitted, capsys):
    doc = json.loads(fitted.read_text())
    median = doc["groups"][0]["median_s"]
    r = _assess_json(capsys, "--fit", str(fitted), "--delay", repr(median))
    for key in ("probability_of_exceedance", "mu", "sigma", "target_pct", "probability_bounds"):
        assert key in r
    assert r["probability_of_exceedance"] == pytest.approx(0.5)
    r = _assess_json(capsys, "--fit", str(fitted), "--delay", "4ms", "--group", "preset=p2")
    g = [g for g in doc["groups"] if g["group"] == {"preset": "p2"}][0]
    z = (math.log(0.004) - g["mu"]) / g["sigma"]
    assert r["probability_of_exceedance"] == pytest.approx(0.5 * math.erfc(-z / math.sqrt(2)))
    lo, hi = r["probability_bounds"]
    assert lo <= r["probability_of_exceedance"] <= hi


def test_assess_text_ductility_and_probability(fitted, capsys):
    argv = ["assess", "--fit", str(fitted), "--delay", "0.004", "--ductility", "2.6"]
    assert main([*argv, "--probability", "0.05"]) == 0
    out = capsys.readouterr().out
    assert "ductility regression" in out and "P(MAX error > 10 %" in out
    assert "allowable delay for P = 0.05" in out
    r = _assess_json(capsys, "--fit", str(fitted), "--probability", "0.05")
    assert "probability_of_exceedance" not in r
    lo, hi = r["allowable_delay_bounds_s"]
    assert lo < r["allowable_delay_s"] < hi
    r = _assess_json(
        capsys,
        "--fit",
        str(fitted),
        "--delay",
        "4ms",
        "--group",
        "preset=p1",
        "ductility_bin=3",
    )
    assert r["group"] == {"preset": "p1", "ductility_bin": ">=2"}


def _write_experiment(path, delay_s, n=8192, dt=1.0 / 1024):
    rng = np.random.default_rng(0)
    t = np.arange(n) * dt
    f = np.array([0.7, 1.3, 2.9])

    def x(tt):
        return 0.02 * np.sin(2 * np.pi * f * tt[:, None] + [0.1, 1.0, 2.0]).sum(axis=1) / 3

    c, m = x(t), x(t - delay_s) + rng.normal(0, 1e-5, n)
    rows = "\n".join(f"{a:.10f},{b:.10e},{d:.10e}" for a, b, d in zip(t, c, m, strict=True))
    path.write_text("time,command,measured\n" + rows + "\n")
    return float(np.max(np.abs(c)))


def test_assess_experiment(fitted, capsys, tmp_path):
    csv = tmp_path / "test.csv"
    peak = _write_experiment(csv, 4.2e-3)
    r = _assess_json(
        capsys, "--fit", str(fitted), "--experiment", str(csv), "--yield-disp", "0.005"
    )
    e = r["experiment"]
    assert abs(e["delay"]["delay_s"] - 4.2e-3) < 0.1e-3
    assert abs(e["delay"]["xcorr_delay_s"] - 4.2e-3) < 0.1e-3
    assert e["delay"]["stderr_s"] > 0
    assert e["ductility"] == pytest.approx(peak / 0.005, rel=1e-6)
    assert r["fit"] == "ductility_regression" and r["ductility"] == pytest.approx(e["ductility"])
    assert r["delay_s"] == pytest.approx(e["delay"]["delay_s"])
    assert 0 <= r["probability_of_exceedance"] <= 1
    assert r["probability_bounds_with_delay_uncertainty"] is not None
    # Text output names both estimates; without --yield-disp the pooled group is used.
    assert main(["assess", "--fit", str(fitted), "--experiment", str(csv)]) == 0
    out = capsys.readouterr().out
    assert "cross-correlation" in out and "group (all)" in out


def test_fit_errors(tmp_path, capsys):
    _fails(capsys, ["fit", str(tmp_path)], "results file not found")
    df = stats.make_synthetic_results().drop(columns=["critical_delay_s"])
    df.to_parquet(tmp_path / "results.parquet")
    _fails(capsys, ["fit", str(tmp_path)], "critical_delay_s")
    df = stats.make_synthetic_results()
    df.to_parquet(tmp_path / "results.parquet")
    _fails(capsys, ["fit", str(tmp_path), "--by", "nope", *FAST], "no such column")
    _fails(capsys, ["fit", str(tmp_path), "--target", "5", *FAST], "no rows with target 5")
    _fails(capsys, ["fit", str(tmp_path), "--ductility-bins", "2,1", *FAST], "increasing")
    df2 = df.assign(target_pct=5.0)
    import pandas as pd

    pd.concat([df, df2]).to_parquet(tmp_path / "results.parquet")
    _fails(capsys, ["fit", str(tmp_path), *FAST], "several targets")


def test_assess_errors(fitted, capsys, tmp_path):
    fit = ["assess", "--fit", str(fitted)]
    _fails(capsys, [*fit, "--delay", "0"], "--delay must be > 0")
    _fails(capsys, [*fit, "--delay=-4ms"], "--delay must be > 0")
    _fails(capsys, [*fit, "--delay", "1e9"], "--delay = 1e+09 s is longer than 1 s")
    _fails(capsys, [*fit, "--delay", "four"], "cannot read 'four' as a time")
    _fails(capsys, [*fit, "--delay", "4ms", "--group", "preset=p9"], "no fit group preset=p9")
    _fails(capsys, [*fit, "--delay", "4ms", "--group", "preset"], "KEY=VALUE")
    _fails(capsys, [*fit, "--delay", "4ms", "--target", "20"], "no fit for target 20")
    _fails(capsys, fit, "give --delay, --experiment or --probability")
    _fails(capsys, [*fit, "--delay", "4ms", "--ductility", "0"], "--ductility must be > 0")
    _fails(capsys, ["assess", "--fit", str(tmp_path / "none.json"), "--delay", "4ms"], "not found")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    _fails(capsys, ["assess", "--fit", str(bad), "--delay", "4ms"], "cannot read")
    csv = tmp_path / "bad.csv"
    csv.write_text("time,cmd,measured\n0,1,2\n")
    _fails(capsys, [*fit, "--experiment", str(csv)], "missing column(s) command")
    csv.write_text("time,command,measured\n0,1,2\n0.001,x,2\n")
    _fails(capsys, [*fit, "--experiment", str(csv)], "line 3: command is not a number")
    _fails(capsys, [*fit, "--delay", "4ms", "--yield-disp", "0.01"], "--yield-disp needs")


def test_assess_without_regression(study, capsys):
    out = study / "noreg.json"
    argv = ["fit", str(study), "--regression", "none", "--out", str(out), "--no-replicates"]
    assert main([*argv, *FAST]) == 0
    capsys.readouterr()
    _fails(
        capsys,
        ["assess", "--fit", str(out), "--delay", "4ms", "--ductility", "2"],
        "no ductility regression",
    )
    r = _assess_json(capsys, "--fit", str(out), "--delay", "4ms")
    assert r["bounds_method"].startswith("corners")


def test_argparse_conflict_exits_2(fitted, tmp_path):
    with pytest.raises(SystemExit) as exc:
        main(["assess", "--fit", str(fitted), "--delay", "4ms", "--experiment", "x.csv"])
    assert exc.value.code == 2


def test_fit_warns_of_a_poor_fit_once_per_group(tmp_path, capsys):
    """A group whose delays are two clusters far apart fails the GoF test: one stderr line.

    Preset ``two`` has half its delays at 1 ms and half at 30 ms (tiny jitter): a
    lognormal law cannot fit two such clusters, so its Anderson-Darling p-value is
    near 0; preset ``one`` is drawn from a lognormal and passes. The report's fit
    table marks the same groups "poor fit".
    """
    df = stats.make_synthetic_results(presets=("one", "two"), seed=3)
    two = (df["preset"] == "two").to_numpy()
    rng = np.random.default_rng(0)
    clusters = np.where(np.arange(two.sum()) % 2 == 0, 1e-3, 3e-2)
    df.loc[two, "critical_delay_s"] = clusters * np.exp(rng.normal(0, 0.01, two.sum()))
    d = tmp_path / "study"
    d.mkdir()
    df.to_parquet(d / "results.parquet")
    assert main(["fit", str(d), "--by", "preset", *FAST]) == 0
    err = capsys.readouterr().err
    warnings = [line for line in err.splitlines() if "poor lognormal fit" in line]
    doc = stats.read_fits(d / "fits.json")
    poor = [g.label for g in doc.groups if stats.poor_fit(g.gof)]
    assert "preset=two" in poor and "preset=one" not in poor
    assert len(warnings) == len(poor), err
    assert all(w.startswith("warning: ") and "< 0.05" in w for w in warnings)
    assert not any("preset=one" in w for w in warnings)

    from rths.report import fit_table

    table = fit_table(doc).to_markdown()
    marked = [line for line in table.splitlines() if "(poor fit)" in line]
    assert len(marked) == len(poor)
    assert all("one" not in line.split("|")[1] for line in marked)


def _sample_experiment_script():
    """orchestration/examples/make_experiment.py, imported from the checkout."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "orchestration/examples/make_experiment.py"
    spec = importlib.util.spec_from_file_location("make_experiment", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module, path.with_name("experiment-6ms.csv")


def test_the_sample_experiment_gives_the_delay_it_was_made_with(fitted, capsys, tmp_path):
    """The README's sample test record: accepted by assess, its delay found again.

    The record is a simulated run with a pure delay of 6 ms sampled at 256 Hz; the
    least-squares estimate was measured 7e-6 ms from it (cross-correlation 6e-4 ms),
    so 0.05 ms is a margin of several thousand and still under a tenth of a sample.
    """
    script, shipped = _sample_experiment_script()
    r = _assess_json(capsys, "--fit", str(fitted), "--experiment", str(shipped))
    d = r["experiment"]["delay"]
    assert abs(d["delay_s"] - script.DELAY_S) < 0.05e-3
    assert abs(d["xcorr_delay_s"] - script.DELAY_S) < 0.05e-3
    assert d["warnings"] == [] and 0 < r["probability_of_exceedance"] < 1
    # the shipped file is what the script writes (6 significant digits each)
    fresh = tmp_path / "fresh.csv"
    script.write(fresh)
    a, b = (np.loadtxt(p, delimiter=",", skiprows=1) for p in (shipped, fresh))
    assert a.shape == b.shape and a.shape[0] > 2000
    np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-10)
