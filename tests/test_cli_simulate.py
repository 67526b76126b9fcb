"""``rths simulate``: outputs and bad input."""

from __future__ import annotations

import csv
import json

import pytest

from rths.cli import main

BASE = ["simulate", "--motion", "farfield/2/a", "--freq", "2"]


def test_json_keys_and_values(capsys):
    assert main(BASE + ["--preset", "linear", "--delay", "2ms", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    for key in (
        "max_error_pct",
        "rms_error_pct",
        "ductility",
        "exact_ductility",
        "peak_displacement",
        "exact_peak_displacement",
        "stable",
    ):
        assert key in doc
    assert doc["max_error_pct"] > 5 and doc["stable"] is True
    assert doc["ductility"] is None  # linear without a yield displacement
    assert doc["mass_kg"] == 1.0  # the force of --history and the energy are for it


def test_delay_spellings_agree(capsys):
    outs = []
    for spelling in ("2ms", "0.002", "0.002s"):
        assert main(BASE + ["--preset", "linear", "--delay", spelling, "--json"]) == 0
        outs.append(json.loads(capsys.readouterr().out)["max_error_pct"])
    assert outs[0] == outs[1] == outs[2]


def test_history_and_plot(tmp_path, capsys):
    hist, png = tmp_path / "h.csv", tmp_path / "f.png"
    args = BASE + [
        "--preset",
        "stiffness-significant",
        "--strength-ratio",
        "3",
        "--delay",
        "3ms",
        "--param",
        "delta_eta=0.05",
        "--history",
        str(hist),
        "--plot",
        str(png),
    ]
    assert main(args) == 0
    with open(hist) as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == [
        "time",
        "displacement",
        "measured_displacement",
        "restoring_force",
        "exact_displacement",
    ]
    assert len(rows) > 1000
    # the measured displacement lags the command by the delay (3 ms ~ 3.07 samples)
    assert float(rows[4][2]) == 0.0 and float(rows[4][1]) != 0.0
    assert png.stat().st_size > 20_000
    assert "MAX error" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--preset", "linear", "--delay=-2ms"], "--delay must be >= 0"),
        (["--preset", "none", "--yield-disp", "0.01", "--param", "n=0"], "n must be > 0"),
        (
            ["--preset", "none", "--yield-disp", "0.01", "--param", "beta=nan"],
            "beta must be finite",
        ),
        (["--preset", "none", "--yield-disp", "inf"], "yield displacement must be finite"),
        (["--preset", "none", "--yield-disp", "0.01", "--param", "bogus=1"], "unknown Bouc-Wen"),
        (["--preset", "none", "--strength-ratio", "0"], "strength ratio must be > 0"),
        (["--preset", "linear", "--delay", "2 parsecs"], "cannot read '2 parsecs' as a time"),
        (["--preset", "linear", "--damping", "-0.1"], "damping ratio must be >= 0"),
        (["--preset", "linear", "--delay", "5"], "--delay = 5 s is longer than 1 s"),
        (
            ["--preset", "none", "--yield-disp", "0.01", "--param", "A=1e10", "--param", "n=0.01"],
            "z_u = (A / (beta + gamma)) ** (1 / n) is not a finite positive number",
        ),
        (["--preset", "linear", "--engine", "native", "--coupling", "jacobi"], "no coupling"),
    ],
)
def test_bad_parameters_exit_2_naming_the_parameter(extra, needle, capsys):
    assert main(BASE + extra) == 2
    err = capsys.readouterr().err
    assert needle in err
    assert "Traceback" not in err


@pytest.mark.parametrize(
    ("content", "needle"),
    [("", "empty"), ("0.0 0.1\n0.01 abc\n", "line 2"), ("time,acc\n", "")],
)
def test_bad_motion_files_exit_2_naming_the_file(tmp_path, content, needle, capsys):
    path = tmp_path / "motion.txt"
    path.write_text(content)
    code = main(["simulate", "--motion", str(path), "--freq", "1", "--preset", "linear"])
    assert code == 2
    err = capsys.readouterr().err
    assert str(path) in err and needle in err
    assert "Traceback" not in err


def test_missing_motion_file(capsys):
    assert (
        main(["simulate", "--motion", "/no/such/file.txt", "--freq", "1", "--preset", "linear"])
        == 2
    )
    assert "/no/such/file.txt" in capsys.readouterr().err


def test_coarse_step_is_noted_not_silent(capsys):
    assert main(BASE + ["--preset", "linear", "--dt", "0.02", "--json"]) == 0
    err = capsys.readouterr().err
    assert "coarser than the record step 0.01 s of farfield/2/a" in err
    assert main(BASE + ["--preset", "linear", "--json"]) == 0
    assert "coarser" not in capsys.readouterr().err
