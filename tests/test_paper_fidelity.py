"""rths against the seed paper itself (Ryan, Chen & Richardson, ICASP12 2015).

``tests/data/seed_tables.json`` is a checked-in copy of the project's
transcription of the paper's Tables 2 and 4 (``shared/seed/tables.json``);
when the shared copy sits beside the checkout, the two must be equal.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path

import pytest

from rths.motions import load_motion
from rths.paper.table4runs import PAPER, TABLE4_TOLERANCE, table4_agreement
from rths.physics import boucwen

DATA = Path(__file__).parent / "data" / "seed_tables.json"
SHARED = Path(__file__).resolve().parents[2] / "shared" / "seed" / "tables.json"
TABLES = json.loads(DATA.read_text(encoding="utf-8"))

# the paper's names -> rths's field names
_NAME = {"lambda": "lambda_"}


@pytest.mark.skipif(not SHARED.is_file(), reason="no shared/seed beside this checkout")
def test_checked_in_tables_equal_the_shared_transcription():
    assert json.loads(SHARED.read_text(encoding="utf-8")) == TABLES


@pytest.mark.parametrize("case", list(TABLES["table2_bouc_wen"]["cases"]))
def test_every_preset_is_table2(case):
    """Each Bouc-Wen preset is exactly its Table 2 column: all 13 parameters."""
    t2 = TABLES["table2_bouc_wen"]
    expected = {**t2["common"], **t2["cases"][case]}
    params = boucwen.PRESETS[case]
    assert params is not None
    got = dataclasses.asdict(params)
    assert set(got) == {_NAME.get(k, k) for k in expected}
    for name, value in expected.items():
        assert got[_NAME.get(name, name)] == value, (case, name)
    # the model-unit convention: z_u = (A / (beta + gamma)) ** (1 / n) = 0.1
    assert params.ultimate_displacement == pytest.approx(0.1, rel=1e-15)


def test_presets_are_table2_and_linear_only():
    assert set(boucwen.PRESETS) == {"linear", *TABLES["table2_bouc_wen"]["cases"]}
    assert boucwen.PRESETS["linear"] is None


def test_no_table2_case_pinches():
    """p = 0 keeps zeta_1 = 0, so h(z) = 1: the rate equals the unpinched one exactly."""
    none = boucwen.PRESETS["none"]
    unpinched = dataclasses.replace(none, zeta_s=0.0)
    P = boucwen.pack(none, 1.0, 2 * math.pi, 0.1)
    Q = boucwen.pack(unpinched, 1.0, 2 * math.pi, 0.1)
    for z in (-0.09, -0.02, 0.0, 0.015, 0.08):
        for eps in (0.0, 0.3, 7.0):
            for sgn in (-1.0, 1.0):
                assert boucwen.rates(P, z, eps, sgn) == boucwen.rates(Q, z, eps, sgn)
    # and p > 0 does pinch near z = q z_u on loading
    pinched = boucwen.pack(dataclasses.replace(none, p=1.0), 1.0, 2 * math.pi, 0.1)
    assert boucwen.rates(pinched, 0.015, 5.0, 1.0)[0] < 0.5 * boucwen.rates(P, 0.015, 5.0, 1.0)[0]


def test_paper_table4_is_the_transcription():
    t4 = TABLES["table4_reliability"]
    for d, row in t4["delays_ms"].items():
        assert PAPER["table4"]["ductility"][d] == row["ductility"]
        assert PAPER["table4"]["max_error_pct"][d] == row["max_error_pct"]
        assert PAPER["table4"]["p_exceedance_pct"][d] == row["probability_of_exceedance_pct"]


def test_table4_agreement_counts_cells_within_tolerance():
    p = PAPER["table4"]
    exact = {
        f"{s}@{d}ms": {
            "ductility": p["ductility"][d][i],
            "max_error_pct": p["max_error_pct"][d][i],
            "p_exceedance_pct": p["p_exceedance_pct"][d][i],
        }
        for d in ("2", "4", "8")
        for i, s in enumerate((1, 2, 3, 4))
    }
    a = table4_agreement(exact)
    assert a["within"] == {"ductility": 12, "max_error_pct": 12, "p_exceedance_pct": 12}
    off = json.loads(json.dumps(exact))
    tol = TABLE4_TOLERANCE
    # just outside each tolerance: ductility +16 %, MAX error 30 % and > 1.5 points off,
    # P 16 points off; just inside for another cell
    off["1@2ms"]["ductility"] *= 1 + tol["ductility_rel"] + 0.01
    off["2@2ms"]["ductility"] *= 1 + tol["ductility_rel"] - 0.01
    off["1@8ms"]["max_error_pct"] = 30.69 * 1.31
    off["4@2ms"]["max_error_pct"] = 2.41 + 1.49  # 62 % off but within 1.5 points
    off["1@4ms"]["p_exceedance_pct"] = 97.0 - 16.0
    off["3@4ms"]["max_error_pct"] = None  # not compared
    b = table4_agreement(off)
    assert b["within"] == {"ductility": 11, "max_error_pct": 10, "p_exceedance_pct": 11}
    assert b["compared"]["max_error_pct"] == 11
    assert b["cells"]["4@2ms"]["max_error_pct"]["within"] is True


#: The seed's Table 3 (ID, event, station), as printed.
TABLE3 = [
    (1, "Northridge", "Beverly Hills-Mulhol"),
    (2, "Northridge", "Canyon County-WLC"),
    (3, "Duze, Turkey", "Bolu"),
    (4, "Hector Mine", "Hector"),
    (5, "Imperial Valley", "Delta"),
    (6, "Imperial Valley", "El Centro Array #11"),
    (7, "Kobe, Japan", "Nishi-Akashi"),
    (8, "Kobe, Japan", "Shin-Osaka"),
    (9, "Kocaeli, Turkey", "Duzce"),
    (10, "Kocaeli, Turkey", "Arcelik"),
    (11, "Landers", "Yermo Fire Station"),
    (12, "Landers", "Cool Water"),
    (13, "Loma Prieta", "Capitola"),
    (14, "Loma Prieta", "Gilroy Array #3"),
    (15, "Manjil, Iran", "Abbar"),
    (16, "Superstition Hills", "El Centro Imp. Co."),
    (17, "Superstition Hills", "Poe Road Temp."),
    (18, "Cape Mendocino", "Rio Dell Over Pass"),
    (19, "Chi-Chi Taiwan", "CHY101"),
    (20, "Chi-Chi Taiwan", "TCU045"),
    (21, "San Bernardino", "LA - Hollywood Stor"),
    (22, "Friuli, Italy", "Tolmezzo"),
]

#: The paper's typos, as FEMA P695 names them (docs/motions.md).
TABLE3_TYPOS = {
    "Canyon County": "Canyon Country",
    "Duze,": "Duzce,",
    "San Bernardino": "San Fernando",
}


def _plain(text: str) -> str:
    """Lower case, letters, digits and '#' only; 'Temp.' and 'Over Pass' spelt FEMA's way."""
    text = text.lower().replace("temp", "").replace("over pass", "overpass")
    return re.sub(r"[^a-z0-9#]", "", text)


def _norm(text: str) -> str:
    for wrong, right in TABLE3_TYPOS.items():
        text = text.replace(wrong, right)
    return _plain(text)


@pytest.mark.parametrize(("number", "event", "station"), TABLE3)
def test_builtin_farfield_order_and_names_are_table3(number, event, station):
    """Record N of the built-in far-field set is the seed's Table 3 record N (both components)."""
    for comp in "ab":
        md = load_motion(f"farfield/{number}/{comp}").metadata
        assert _norm(md["event"]) == _norm(event), (number, md["event"], event)
        assert _norm(md["station"]) == _norm(station), (number, md["station"], station)


def test_table3_typos_are_only_the_known_ones():
    """Without the typo map exactly three records differ: 2 (station), 3 and 21 (event)."""
    differ = set()
    for number, event, station in TABLE3:
        md = load_motion(f"farfield/{number}/a").metadata
        if _plain(md["event"]) != _plain(event) or _plain(md["station"]) != _plain(station):
            differ.add(number)
    assert differ == {2, 3, 21}
