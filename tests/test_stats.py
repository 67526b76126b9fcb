"""Lognormal fits of critical delays, bootstrap intervals, GoF, and exceedance probabilities."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from rths import stats
from rths.errors import RthsInputError
from rths.stats import reliability
from rths.stats.lognormal import _tight_fmin

MU, SIGMA = math.log(0.02), 0.5


def _paired_sample(rng: np.random.Generator, n_records: int, rho: float = 0.5):
    """ln-delays of paired components (a/b of each record), correlation rho within a record."""
    z = np.repeat(rng.standard_normal(n_records), 2)
    e = rng.standard_normal(2 * n_records)
    y = MU + SIGMA * (math.sqrt(rho) * z + math.sqrt(1 - rho) * e)
    return np.exp(y), np.repeat(np.arange(n_records), 2)


# --------------------------------------------------------------------------- #
# Point estimates
# --------------------------------------------------------------------------- #
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_mle_equals_closed_form(seed):
    rng = np.random.default_rng(seed)
    tau = np.exp(rng.normal(MU, SIGMA, 44))
    mu, sigma = stats.fit_lognormal(tau)
    y = np.log(tau)
    assert mu == pytest.approx(y.mean(), abs=1e-6)
    assert sigma == pytest.approx(y.std(ddof=0), abs=1e-6)  # population std, not ddof=1


def _censored_sample(rng, n, frac):
    y = rng.normal(MU, SIGMA, n)
    bound = MU + SIGMA * sps.norm.ppf(1 - frac)
    cens = y > bound
    y[cens] = bound
    return np.exp(y), cens


def _nll(params, y, cens):
    mu, sigma = params
    return -(sps.norm.logpdf(y[~cens], mu, sigma).sum() + sps.norm.logsf(y[cens], mu, sigma).sum())


def _observed_info_se(mu, sigma, y, cens, h=1e-4):
    """Standard errors from a finite-difference Hessian of the censored negative log-lik."""
    x0 = np.array([mu, sigma])
    H = np.empty((2, 2))
    for i in range(2):
        for j in range(2):
            ei, ej = np.eye(2)[i] * h, np.eye(2)[j] * h
            H[i, j] = (
                _nll(x0 + ei + ej, y, cens)
                - _nll(x0 + ei - ej, y, cens)
                - _nll(x0 - ei + ej, y, cens)
                + _nll(x0 - ei - ej, y, cens)
            ) / (4 * h * h)
    return np.sqrt(np.diag(np.linalg.inv(H)))


def test_censored_mle_recovers_truth():
    rng = np.random.default_rng(7)
    tau, cens = _censored_sample(rng, 2000, 0.2)
    assert 0.17 < cens.mean() < 0.23
    mu, sigma = stats.fit_lognormal(tau, cens)
    se_mu, se_sigma = _observed_info_se(mu, sigma, np.log(tau), cens)
    assert abs(mu - MU) < 3 * se_mu
    assert abs(sigma - SIGMA) < 3 * se_sigma
    # Ignoring the censoring would bias sigma low: the censored fit is not that.
    naive = np.log(tau).std()
    assert naive < sigma - 3 * se_sigma


def test_censored_forms_agree():
    """Normal fit on ln tau, lognorm(floc=0) and the Newton solver give the same MLE."""
    rng = np.random.default_rng(11)
    tau, cens = _censored_sample(rng, 300, 0.3)
    mu, sigma = stats.fit_lognormal(tau, cens)
    data = sps.CensoredData(uncensored=tau[~cens], right=tau[cens])
    s, loc, scale = sps.lognorm.fit(data, floc=0, optimizer=_tight_fmin)
    assert loc == 0
    assert math.log(scale) == pytest.approx(mu, abs=1e-6)
    assert s == pytest.approx(sigma, abs=1e-6)
    beta, sig = stats.censored_normal_mle(np.log(tau), cens)
    assert beta[0] == pytest.approx(mu, abs=1e-6)
    assert sig == pytest.approx(sigma, abs=1e-6)


def test_censored_newton_weights_equal_repetition():
    rng = np.random.default_rng(3)
    tau, cens = _censored_sample(rng, 60, 0.25)
    y = np.log(tau)
    W = rng.integers(0, 4, size=(4, y.size)).astype(float)
    beta, sig = stats.censored_normal_mle(y, cens, weights=W)
    for k in range(W.shape[0]):
        rep = W[k].astype(int)
        mu_k, sg_k = stats.fit_lognormal(np.repeat(tau, rep), np.repeat(cens, rep))
        assert beta[k, 0] == pytest.approx(mu_k, abs=1e-6)
        assert sig[k] == pytest.approx(sg_k, abs=1e-6)


def test_newton_without_censoring_is_least_squares():
    rng = np.random.default_rng(5)
    x = rng.normal(size=80)
    X = np.column_stack([np.ones_like(x), x])
    y = 1.0 - 0.5 * x + 0.3 * rng.normal(size=80)
    beta, sig = stats.censored_normal_mle(y, None, X)
    ols, rss, *_ = np.linalg.lstsq(X, y, rcond=None)
    np.testing.assert_allclose(beta, ols, atol=1e-8)
    assert sig == pytest.approx(math.sqrt(rss[0] / y.size), rel=1e-8)


def test_degenerate_newton_weight_is_nan():
    y = np.array([0.0, 1.0, 2.0])
    cens = np.array([False, True, True])
    beta, sig = stats.censored_normal_mle(y, cens, weights=np.array([[0.0, 1.0, 2.0]]))
    assert np.isnan(beta[0, 0]) and np.isnan(sig[0])


def test_fit_needs_two_uncensored():
    with pytest.raises(RthsInputError, match="two different uncensored"):
        stats.fit_lognormal([0.01, 0.02, 0.03], [True, True, False])
    with pytest.raises(RthsInputError):
        stats.fit_lognormal([0.01, -0.02])
    with pytest.raises(RthsInputError):
        stats.fit_lognormal([])


# --------------------------------------------------------------------------- #
# Bootstrap
# --------------------------------------------------------------------------- #
def test_bootstrap_coverage():
    """90 % cluster-bootstrap (BCa) intervals cover the truth at about 90 %."""
    rng = np.random.default_rng(2024)
    n_rep, hits_mu, hits_sigma = 200, 0, 0
    for _ in range(n_rep):
        tau, rec = _paired_sample(rng, 22)
        b = stats.cluster_bootstrap(tau, None, rec, confidence_level=0.9, n_resamples=999, rng=rng)
        hits_mu += b.mu[0] <= MU <= b.mu[1]
        hits_sigma += b.sigma[0] <= SIGMA <= b.sigma[1]
    assert 0.80 <= hits_mu / n_rep <= 0.97
    # sigma from 22 records: its intervals undercover a little (about 0.82 in a
    # 400-replication run), hence the looser lower limit.
    assert 0.72 <= hits_sigma / n_rep <= 0.97


def test_bootstrap_coverage_censored():
    rng = np.random.default_rng(99)
    n_rep, hits = 60, 0
    bound = math.exp(MU + SIGMA * sps.norm.ppf(0.8))
    for _ in range(n_rep):
        tau, rec = _paired_sample(rng, 22)
        cens = tau > bound
        tau = np.minimum(tau, bound)
        b = stats.cluster_bootstrap(tau, cens, rec, confidence_level=0.9, n_resamples=499, rng=rng)
        hits += b.mu[0] <= MU <= b.mu[1]
    assert 0.75 <= hits / n_rep <= 1.0


def test_cluster_bootstrap_wider_than_row_bootstrap():
    """With strongly correlated components, resampling rows understates uncertainty."""
    rng = np.random.default_rng(1)
    tau, rec = _paired_sample(rng, 22, rho=0.9)
    clus = stats.cluster_bootstrap(tau, None, rec, n_resamples=2000, rng=1)
    rows = stats.cluster_bootstrap(tau, None, None, n_resamples=2000, rng=1)
    assert clus.n_clusters == 22 and rows.n_clusters == 44
    assert clus.se_mu > 1.2 * rows.se_mu
    assert clus.mu[0] < stats.fit_lognormal(tau)[0] < clus.mu[1]
    assert clus.median_s == pytest.approx(tuple(np.exp(clus.mu)))
    assert clus.replicates_mu.size == 2000


def test_bootstrap_degenerate_resamples_fall_back():
    """Resamples with every record censored have no MLE; they are dropped, not NaN CIs."""
    rng = np.random.default_rng(4)
    tau = np.exp(rng.normal(MU, SIGMA, 44))
    rec = np.repeat(np.arange(22), 2)
    cens = rec >= 4  # only records 0..3 uncensored
    tau[cens] = 0.2
    b = stats.cluster_bootstrap(tau, cens, rec, n_resamples=500, rng=0)
    assert b.n_degenerate > 0
    assert b.method == "percentile"
    assert np.all(np.isfinite(b.mu)) and np.all(np.isfinite(b.sigma))


def test_bootstrap_needs_three_records():
    with pytest.raises(RthsInputError, match="at least 3 records"):
        stats.cluster_bootstrap([0.01, 0.02, 0.03, 0.04], None, [1, 1, 2, 2])


# --------------------------------------------------------------------------- #
# Goodness of fit and Q-Q
# --------------------------------------------------------------------------- #
def test_gof_lognormal_and_not():
    rng = np.random.default_rng(8)
    good = stats.lognormal_gof(np.exp(rng.normal(MU, SIGMA, 44)), rng=0)
    assert set(good) == {"statistic", "pvalue", "test"}
    assert good["pvalue"] > 0.01 and "Anderson-Darling" in good["test"]
    # Two well separated clusters of ln tau are far from normal.
    bad = np.exp(np.concatenate([rng.normal(-5, 0.05, 30), rng.normal(-3, 0.05, 30)]))
    assert stats.lognormal_gof(bad, rng=0)["pvalue"] < 0.01
    ks = stats.lognormal_gof(bad, statistic="ks", rng=0)
    assert "Kolmogorov" in ks["test"]


def test_gof_censored_is_none():
    assert stats.lognormal_gof([0.01, 0.02, 0.03, 0.05], [False, False, False, True]) is None


def test_qq_positions():
    rng = np.random.default_rng(0)
    tau = np.exp(rng.normal(MU, SIGMA, 20))
    q = stats.qq_data(tau)
    n = tau.size
    np.testing.assert_allclose(q["plotting_position"], (np.arange(1, n + 1) - 0.5) / n)
    np.testing.assert_allclose(q["sample_ln"], np.sort(np.log(tau)))
    np.testing.assert_allclose(q["theoretical_ln"], q["mu"] + q["sigma"] * q["theoretical_z"])
    # Censoring: positions of uncensored points from Kaplan-Meier, still increasing.
    cens = tau > np.quantile(tau, 0.7)
    qc = stats.qq_data(np.where(cens, np.quantile(tau, 0.7), tau), cens)
    assert qc["sample_ln"].size == (~cens).sum()
    assert np.all(np.diff(qc["plotting_position"]) > 0)
    assert qc["plotting_position"][0] == pytest.approx(0.5 / n)


def test_ductility_bins():
    lab = stats.ductility_bin_labels([0.5, 1.0, 1.9, 2.0, 7.9, 8.0, math.nan], [1, 2, 4, 8])
    assert list(lab) == ["<1", "[1, 2)", "[1, 2)", "[2, 4)", "[4, 8)", ">=8", None]
    with pytest.raises(RthsInputError):
        stats.ductility_bin_labels([1.0], [2, 1])


# --------------------------------------------------------------------------- #
# Whole tables
# --------------------------------------------------------------------------- #
def test_synthetic_results_schema():
    df = stats.make_synthetic_results(censor_at_s=0.03, n_errors=3)
    for col in (
        "task_id record_id record component event station pga_g natural_frequency "
        "damping_ratio preset scale yield_displacement strength_ratio actuator integrator dt "
        "target_pct critical_delay_s censored ductility ductility_at_critical status error "
        "engine rths_version"
    ).split():
        assert col in df.columns
    assert len(df) == 44 and df["censored"].any() and (df["status"] == "error").sum() == 3
    assert set(df["component"]) == {"a", "b"}


def test_fit_results_document(tmp_path):
    df = stats.make_synthetic_results(
        n_records=22, censor_at_s=0.04, n_errors=2, presets=("p1", "p2"), seed=3
    )
    rows, excluded = stats.select_usable_rows(df)
    assert excluded == {"status_not_ok": 2, "no_critical_delay": 0}
    doc = stats.fit_results(
        rows, by=["preset"], ductility_bins=[1, 2, 4], n_resamples=300, excluded=excluded
    )
    for key in ("estimator", "rths_version", "source", "groups", "ductility_regression"):
        assert key in doc
    assert doc["excluded"]["status_not_ok"] == 2
    pooled = doc["groups"][0]
    assert pooled["group"] == {} and pooled["n"] == 86
    for g in doc["groups"]:
        for key in ("group", "n", "n_censored", "mu", "sigma", "median_s", "ci", "gof"):
            assert key in g
        assert g["target_pct"] == 10.0
        assert g["median_s"] == pytest.approx(math.exp(g["mu"]))
        if g["ci"] is not None:
            assert set(g["ci"]) >= {"mu", "sigma", "median_s", "confidence_level"}
            assert g["ci"]["mu"][0] < g["mu"] < g["ci"]["mu"][1]
    keys = [g["group"] for g in doc["groups"]]
    assert {"preset": "p1"} in keys and {"preset": "p2"} in keys
    assert any(set(k) == {"preset", "ductility_bin"} for k in keys)
    # JSON round trip, NaN-free.
    path = stats.write_fits(doc, tmp_path / "fits.json")
    back = stats.read_fits(path)
    assert back["groups"][0]["mu"] == pytest.approx(pooled["mu"])
    assert "NaN" not in path.read_text()


def test_fit_results_errors():
    df = stats.make_synthetic_results()
    rows, _ = stats.select_usable_rows(df)
    with pytest.raises(RthsInputError, match="no such column"):
        stats.fit_results(rows, by=["nonsense"], n_resamples=100)
    with pytest.raises(RthsInputError, match="no rows with target"):
        stats.fit_results(rows, target_pct=5.0, n_resamples=100)
    two = pd.concat([rows, rows.assign(target_pct=5.0)])
    with pytest.raises(RthsInputError, match="several targets"):
        stats.fit_results(two, n_resamples=100)
    doc = stats.fit_results(two, target_pct=5.0, n_resamples=100, regression=None)
    assert doc["target_pct"] == 5.0 and doc["excluded"]["other_target"] == len(rows)


def test_load_results_errors(tmp_path):
    with pytest.raises(RthsInputError, match="not found"):
        stats.load_results(tmp_path)
    df = stats.make_synthetic_results().drop(columns=["critical_delay_s"])
    df.to_parquet(tmp_path / "results.parquet")
    with pytest.raises(RthsInputError, match="critical_delay_s"):
        stats.load_results(tmp_path)
    df = stats.make_synthetic_results(n_errors=44)
    df.to_parquet(tmp_path / "results.parquet")
    with pytest.raises(RthsInputError, match="no usable critical delays"):
        stats.load_results(tmp_path)
    (tmp_path / "bad.parquet").write_text("not parquet")
    with pytest.raises(RthsInputError, match="cannot read"):
        stats.load_results(tmp_path / "bad.parquet")


def test_cluster_keys_ignore_component():
    df = stats.make_synthetic_results(n_records=3)
    keys = stats.cluster_keys(df)
    assert keys.nunique() == 3
    assert keys.iloc[0] == keys.iloc[1] == "farfield/1"


def test_cluster_keys_by_rsn_keep_the_fema_far_field_clusters():
    from rths.motions import list_motions

    rows = list_motions("farfield")
    df = pd.DataFrame(
        {
            "record_id": [r["id"] for r in rows],
            "record": [r["record"] for r in rows],
            "rsn": [r["rsn"] for r in rows],
        }
    )
    assert len(df) == 44
    by_rsn = stats.cluster_keys(df)
    by_record = stats.cluster_keys(df.drop(columns="rsn"))
    assert by_rsn.nunique() == by_record.nunique() == 22
    # the same partition of the rows: each RSN is exactly one record
    pairs = pd.DataFrame({"rsn": by_rsn, "record": by_record}).drop_duplicates()
    assert len(pairs) == 22
    assert by_rsn.iloc[0] == by_rsn.iloc[1] == f"rsn:{rows[0]['rsn']}"


def test_cluster_keys_join_the_component_files_of_one_record():
    # Motion files: ``record`` is the file's position, so without the RSN the
    # two components of RSN 953 would be two clusters.
    df = pd.DataFrame(
        {
            "record_id": [
                "rec/RSN953_NORTHR_MUL009.AT2",
                "rec/RSN953_NORTHR_MUL279.AT2",
                "rec/other.txt",
                "farfield/1/a",
            ],
            "record": [1, 2, 3, 1],
            "rsn": [953, 953, None, 953],  # nullable: read back as float
        }
    )
    keys = stats.cluster_keys(df)
    assert list(keys) == ["rsn:953", "rsn:953", "rec/3", "rsn:953"]
    assert stats.cluster_keys(df.astype({"rsn": "Int64"})).equals(keys)
    # no RSN anywhere: the record keys, as before
    assert list(stats.cluster_keys(df.assign(rsn=None))) == [
        "rec/1",
        "rec/2",
        "rec/3",
        "farfield/1",
    ]
    # the bootstrap sees 2 clusters, not 4
    fit = stats.fit_group(
        df.assign(critical_delay_s=[0.010, 0.012, 0.008, 0.011], censored=False, target_pct=10.0),
        n_resamples=50,
        rng=0,
    )
    assert fit.n_clusters == 2


def test_ductility_regression_recovers_slope():
    df = stats.make_synthetic_results(n_records=300, ductility_slope=-0.5, rho=0.3, seed=0)
    rows, _ = stats.select_usable_rows(df)
    reg = stats.fit_ductility_regression(rows, n_resamples=300)
    assert reg["coefficients"]["ln_ductility"] == pytest.approx(-0.5, abs=0.1)
    assert reg["coefficients"]["intercept"] == pytest.approx(MU, abs=0.1)
    assert reg["sigma"] == pytest.approx(SIGMA, abs=0.05)
    lo, hi = reg["ci"]["coefficients"]["ln_ductility"]
    assert lo < reg["coefficients"]["ln_ductility"] < hi
    assert len(reg["replicates"]["sigma"]) == 300
    # With censoring the Tobit fit still recovers the slope.
    dfc = stats.make_synthetic_results(
        n_records=300, ductility_slope=-0.5, rho=0.3, seed=0, censor_at_s=0.018
    )
    rows_c, _ = stats.select_usable_rows(dfc)
    assert rows_c["censored"].mean() > 0.15
    reg_c = stats.fit_ductility_regression(rows_c, n_resamples=300)
    for name, truth in (("ln_ductility", -0.5), ("intercept", MU)):
        lo, hi = reg_c["ci"]["coefficients"][name]
        se = (hi - lo) / (2 * 1.96)
        assert abs(reg_c["coefficients"][name] - truth) < 3 * se
    lo, hi = reg_c["ci"]["sigma"]
    assert abs(reg_c["sigma"] - SIGMA) < 3 * (hi - lo) / (2 * 1.96)


def test_ductility_regression_frequency_and_sigma_model():
    df = stats.make_synthetic_results(n_records=100, ductility_slope=-0.5, frequencies=(1, 4))
    rows, _ = stats.select_usable_rows(df)
    reg = stats.fit_ductility_regression(
        rows, with_frequency=True, sigma_model="abs-residual", n_resamples=200
    )
    assert reg["covariates"] == ["ln_ductility", "ln_natural_frequency"]
    assert abs(reg["coefficients"]["ln_natural_frequency"]) < 0.15  # no effect simulated
    p = reliability.regression_parameters(reg, 2.5, 2.0)
    sc = reg["sigma_coefficients"]
    assert p["sigma"] == pytest.approx(sc["intercept"] + sc["ln_ductility"] * math.log(2.5))
    assert p["sigma"] == pytest.approx(SIGMA, abs=0.1)
    with pytest.raises(RthsInputError, match="--freq"):
        reliability.regression_parameters(reg, 2.5)


# --------------------------------------------------------------------------- #
# Probability of exceedance
# --------------------------------------------------------------------------- #
def test_probability_at_median_is_half():
    assert reliability.probability_of_exceedance(math.exp(MU), MU, SIGMA) == pytest.approx(0.5)
    p = reliability.probability_of_exceedance(math.exp(MU + SIGMA), MU, SIGMA)
    assert p == pytest.approx(sps.norm.cdf(1.0))


def test_allowable_delay_round_trip():
    probs = np.array([1e-4, 0.01, 0.1, 0.5, 0.9, 0.999])
    d = reliability.allowable_delay(probs, MU, SIGMA)
    np.testing.assert_allclose(reliability.probability_of_exceedance(d, MU, SIGMA), probs)
    delays = np.array([1e-4, 1e-3, 0.02, 0.3])
    back = reliability.allowable_delay(
        reliability.probability_of_exceedance(delays, MU, SIGMA), MU, SIGMA
    )
    np.testing.assert_allclose(back, delays, rtol=1e-9)


def test_probability_input_errors():
    with pytest.raises(RthsInputError):
        reliability.probability_of_exceedance(0.0, MU, SIGMA)
    with pytest.raises(RthsInputError):
        reliability.probability_of_exceedance(-1e-3, MU, SIGMA)
    with pytest.raises(RthsInputError):
        reliability.allowable_delay(1.0, MU, SIGMA)


@pytest.fixture(scope="module")
def fits_doc():
    df = stats.make_synthetic_results(
        censor_at_s=0.05, presets=("p1", "p2"), frequencies=(1.0, 2.0), ductility_slope=-0.3
    )
    rows, excluded = stats.select_usable_rows(df)
    doc = stats.fit_results(
        rows,
        by=["preset", "natural_frequency"],
        ductility_bins=[2],
        n_resamples=400,
        excluded=excluded,
    )
    return json.loads(doc.dumps())  # as read back from a file


def test_select_group(fits_doc):
    assert reliability.select_group(fits_doc)["group"] == {}
    g = reliability.select_group(fits_doc, {"preset": "p2", "natural_frequency": "2"})
    assert g["group"] == {"preset": "p2", "natural_frequency": 2.0}
    g = reliability.select_group(
        fits_doc, {"preset": "p1", "natural_frequency": "1", "ductility_bin": "3.1"}
    )
    assert g["group"]["ductility_bin"] == ">=2"
    with pytest.raises(RthsInputError, match="no fit group"):
        reliability.select_group(fits_doc, {"preset": "p3", "natural_frequency": "1"})
    with pytest.raises(RthsInputError, match="no fit group"):
        reliability.select_group(fits_doc, {"preset": "p1"})  # keys must match exactly
    with pytest.raises(RthsInputError, match="target"):
        reliability.select_group(fits_doc, target_pct=5.0)
    with pytest.raises(RthsInputError, match="KEY=VALUE"):
        reliability.parse_group_args(["preset"])


def test_assess_bounds(fits_doc):
    g = fits_doc["groups"][0]
    r = reliability.assess(fits_doc, g["median_s"], probability=0.1)
    assert r["probability_of_exceedance"] == pytest.approx(0.5)
    lo, hi = r["probability_bounds"]
    assert lo < 0.5 < hi
    assert r["bounds_method"].startswith("bootstrap")
    alo, ahi = r["allowable_delay_bounds_s"]
    assert alo < r["allowable_delay_s"] < ahi
    assert reliability.probability_of_exceedance(
        r["allowable_delay_s"], r["mu"], r["sigma"]
    ) == pytest.approx(0.1)
    # Without replicates the bounds come from the corners of the CI box.
    doc2 = json.loads(json.dumps(fits_doc))
    for gg in doc2["groups"]:
        gg.pop("replicates", None)
    r2 = reliability.assess(doc2, 0.01)
    r1 = reliability.assess(fits_doc, 0.01)
    assert r2["bounds_method"].startswith("corners")
    ci = doc2["groups"][0]["ci"]
    corners = [
        reliability.probability_of_exceedance(0.01, m, s) for m in ci["mu"] for s in ci["sigma"]
    ]
    assert r2["probability_bounds"] == pytest.approx([min(corners), max(corners)])
    assert (
        r2["probability_bounds"][0] < r1["probability_of_exceedance"] < r2["probability_bounds"][1]
    )
    # Delay uncertainty widens the bounds.
    r3 = reliability.assess(fits_doc, 0.01, delay_stderr_s=0.002)
    w3 = r3["probability_bounds_with_delay_uncertainty"]
    assert w3[1] - w3[0] > r1["probability_bounds"][1] - r1["probability_bounds"][0]


def test_assess_ductility(fits_doc):
    reg = fits_doc["ductility_regression"]
    r = reliability.assess(fits_doc, 0.01, ductility=2.6)
    mu = reg["coefficients"]["intercept"] + reg["coefficients"]["ln_ductility"] * math.log(2.6)
    assert r["fit"] == "ductility_regression"
    assert r["mu"] == pytest.approx(mu) and r["sigma"] == pytest.approx(reg["sigma"])
    assert r["probability_bounds"][0] < r["probability_of_exceedance"] < r["probability_bounds"][1]
    with pytest.raises(RthsInputError, match="not both"):
        reliability.assess(fits_doc, 0.01, ductility=2.6, group={"preset": "p1"})
    with pytest.raises(RthsInputError, match="> 0"):
        reliability.assess(fits_doc, 0.0)
