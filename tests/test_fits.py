"""The typed fits document (rths.stats.fitsdocument): JSON round trip, selection, errors, the one JSON cleaner."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from rths import stats
from rths.errors import RthsInputError
from rths.stats import reliability
from rths.stats.fitsdocument import (
    FITS_FORMAT_VERSION,
    DuctilityRegression,
    FitsDocument,
    GroupEntry,
    jsonable,
)

DATA = Path(__file__).parent / "data"
#: Written by write_fits before the fits document was typed (rths 0.x dict writer).
FIXTURES = [DATA / "fits_v1.json", DATA / "fits_v1_frequency.json"]


@pytest.fixture(scope="module")
def doc() -> FitsDocument:
    df = stats.make_synthetic_results(
        n_records=10, censor_at_s=0.05, presets=("stiffness-slight", "stiffness-moderate"), seed=7
    )
    rows, excluded = stats.select_usable_rows(df)
    return stats.fit_results(
        rows, by=["preset"], ductility_bins=[2, 4], n_resamples=150, excluded=excluded
    )


# --------------------------------------------------------------------------- #
# JSON round trip
# --------------------------------------------------------------------------- #
@pytest.mark.parametrize("path", FIXTURES, ids=lambda p: p.name)
def test_a_file_written_before_reads_and_writes_back_byte_for_byte(path, tmp_path):
    back = stats.write_fits(stats.read_fits(path), tmp_path / "fits.json")
    assert back.read_bytes() == path.read_bytes()
    # the dict view has the file's keys, in the file's order, all the way down
    assert FitsDocument.read(path).to_dict() == json.loads(path.read_text())
    assert list(FitsDocument.read(path).to_dict()) == list(json.loads(path.read_text()))


def test_fitted_document_is_typed_and_round_trips(doc, tmp_path):
    assert isinstance(doc, FitsDocument)
    assert all(isinstance(g, GroupEntry) for g in doc.groups)
    assert isinstance(doc.ductility_regression, DuctilityRegression)
    assert doc.format == "rths-fits" and doc.format_version == FITS_FORMAT_VERSION
    path = doc.write(tmp_path / "a.json")
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text
    again = FitsDocument.read(path).write(tmp_path / "b.json")
    assert again.read_text() == text
    assert json.loads(text) == jsonable(doc)


def test_keys_this_version_does_not_know_are_kept(tmp_path):
    d = json.loads(FIXTURES[1].read_text())
    d["from_the_future"] = {"x": 1}
    d["groups"][0]["extra_stat"] = 0.5
    d["ductility_regression"]["extra_reg"] = [1, 2]
    p = tmp_path / "f.json"
    p.write_text(json.dumps(d))
    back = FitsDocument.read(p)
    assert back.extra == {"from_the_future": {"x": 1}}
    assert back.groups[0].extra == {"extra_stat": 0.5}
    assert json.loads(back.dumps()) == d


def test_document_is_read_only_but_reads_like_the_dict(doc):
    with pytest.raises(dataclasses.FrozenInstanceError):
        doc.target_pct = 5.0
    with pytest.raises(TypeError):
        doc["target_pct"] = 5.0
    assert doc["groups"][0]["mu"] == doc.groups[0].mu
    assert doc["ductility_regression"]["sigma"] == doc.ductility_regression.sigma
    assert {**doc}["target_pct"] == doc.target_pct == 10.0
    changed = doc.replace(created_utc="then")
    assert changed.created_utc == "then" and doc.created_utc != "then"


# --------------------------------------------------------------------------- #
# Selection
# --------------------------------------------------------------------------- #
def _two_targets(doc: FitsDocument) -> FitsDocument:
    other = [dataclasses.replace(g, target_pct=5.0, mu=g.mu - 1) for g in doc.groups]
    return doc.replace(groups=doc.groups + tuple(other), target_pct=None)


def test_selection_by_target(doc):
    assert [g.label for g in doc.for_target()] == [g.label for g in doc.groups]
    both = _two_targets(doc)
    assert both.targets() == [5.0, 10.0]
    with pytest.raises(
        RthsInputError, match=r"several targets \(5, 10 %\); choose one with --target"
    ):
        both.for_target()
    five = both.for_target(5.0)
    assert {g.target_pct for g in five} == {5.0} and len(five) == len(doc.groups)
    with pytest.raises(RthsInputError, match=r"no fit for target 20 % \(targets: 5, 10\)"):
        both.for_target(20.0)
    g = both.group({"preset": "stiffness-slight"}, target_pct=5.0)
    assert g.target_pct == 5.0 and g.mu == pytest.approx(
        doc.group({"preset": "stiffness-slight"}).mu - 1
    )


def test_group_pooled_and_groups_by_are_in_reading_order(doc):
    assert doc.pooled() is doc.group() and doc.pooled().is_pooled
    # boucwen's order of presets, not alphabetical
    assert list(doc.groups_by("preset")) == ["stiffness-slight", "stiffness-moderate"]
    shuffled = doc.replace(groups=tuple(reversed(doc.groups)))
    assert list(shuffled.groups_by("preset")) == ["stiffness-slight", "stiffness-moderate"]
    listed = shuffled.for_target()
    assert listed[0].is_pooled
    bins = [g.group["ductility_bin"] for g in listed if "ductility_bin" in g.group]
    assert bins[:3] == ["<2", "[2, 4)", ">=4"]  # by lower edge, not as text
    bin_group = doc.group(
        {"preset": "stiffness-moderate", "ductility_bin": "3"}
    )  # a value in the bin
    assert bin_group.group == {"preset": "stiffness-moderate", "ductility_bin": "[2, 4)"}
    with pytest.raises(RthsInputError, match="no fit group preset=none; groups: \\(all\\); "):
        doc.group({"preset": "none"})
    assert doc.regression_for() is doc.ductility_regression
    assert doc.regression_for(5.0) is None


def test_reliability_and_report_select_the_same_groups(doc):
    as_dict = json.loads(doc.dumps())
    for criteria in (None, {"preset": "stiffness-moderate"}):
        assert reliability.select_group(as_dict, criteria) == doc.group(criteria)
    law = reliability.ductility_law(as_dict)
    assert law.source == "ductility_regression" and not law.uses_frequency
    par = reliability.regression_parameters(doc.ductility_regression, 2.5)
    assert law.parameters(2.5) == (par["mu"], par["sigma"])
    assert math.isnan(law.probability(0.01, math.nan))
    pooled = reliability.ductility_law(doc.replace(ductility_regression=None))
    assert pooled.source == "pooled group"
    assert pooled.parameters(7.0) == (doc.pooled().mu, doc.pooled().sigma)
    p = reliability.probability_of_exceedance(0.01, doc.pooled().mu, doc.pooled().sigma)
    assert pooled.probability(0.01, 7.0) == p


# --------------------------------------------------------------------------- #
# Errors name the file
# --------------------------------------------------------------------------- #
def _write(tmp_path: Path, d) -> Path:
    p = tmp_path / "bad.json"
    p.write_text(d if isinstance(d, str) else json.dumps(d))
    return p


def _fixture() -> dict:
    return json.loads(FIXTURES[1].read_text())


@pytest.mark.parametrize(
    "change, message",
    [
        (
            lambda d: d.update(format_version=2),
            "format_version 2 of the fits file is not supported",
        ),
        (
            lambda d: d.update(format="rths-study"),
            "is not an rths fits file \\(format 'rths-study'",
        ),
        (lambda d: d.pop("groups"), "is not an rths fits file \\(no 'groups' list\\)"),
        (lambda d: d["groups"][1].pop("sigma"), "group 1 lacks group/mu/sigma/target_pct"),
        (lambda d: d["groups"][2].update(mu="small"), "group 2: mu must be a number, got 'small'"),
        (lambda d: d["groups"][0].update(group=[1]), "group 0: group must be an object"),
        (
            lambda d: d["ductility_regression"].pop("coefficients"),
            "ductility_regression lacks coefficients",
        ),
    ],
)
def test_malformed_or_wrong_version_file_names_the_file(tmp_path, change, message):
    d = _fixture()
    change(d)
    p = _write(tmp_path, d)
    with pytest.raises(RthsInputError, match=message) as err:
        stats.read_fits(p)
    assert str(err.value).startswith(str(p)) and "\n" not in str(err.value)


def test_not_json_gives_line_and_column(tmp_path):
    p = _write(tmp_path, '{"groups": [\n  {"mu": 1,}\n]}')
    with pytest.raises(RthsInputError, match=r"cannot read .*bad.json as JSON: .*line 2 column"):
        stats.read_fits(p)
    with pytest.raises(RthsInputError, match="fits file not found"):
        stats.read_fits(tmp_path / "missing.json")


# --------------------------------------------------------------------------- #
# The one JSON cleaner
# --------------------------------------------------------------------------- #
def test_jsonable_makes_strict_json():
    value = {
        "nan": math.nan,
        "inf": -math.inf,
        "np": np.float64(np.nan),
        "f32": np.float32(1.5),
        "i": np.int64(3),
        "b": np.bool_(True),
        "arr": np.array([1.0, np.nan]),
        "t": (1, (2.0, math.inf)),
        4: "key",
    }
    out = jsonable(value)
    assert out == {
        "nan": None,
        "inf": None,
        "np": None,
        "f32": 1.5,
        "i": 3,
        "b": True,
        "arr": [1.0, None],
        "t": [1, [2.0, None]],
        "4": "key",
    }
    json.dumps(out, allow_nan=False)  # raises if anything non-JSON is left
    assert type(out["i"]) is int and type(out["b"]) is bool
