"""One vocabulary across the ``rths`` commands (docs/cli.md).

Every help renders (no stray ``%%``), every ``--engine`` help prints its
default, the old spellings still parse and say they are deprecated, the table
in docs/cli.md names every option, the minimal ``simulate`` runs, and a bad
value is the error reported before a missing partner or file.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import pytest

from rths.cli import build_parser, main
from rths.cli._options import DEFAULT_STRENGTH_RATIO

CLI_DOC = Path(__file__).resolve().parents[1] / "docs" / "cli.md"


def _parsers(parser: argparse.ArgumentParser | None = None, name: str = "rths"):
    """Every (sub)command parser, with its command name."""
    parser = parser or build_parser()
    yield name, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub_name, sub in action.choices.items():
                yield from _parsers(sub, f"{name} {sub_name}")


PARSERS = dict(_parsers())


def _options(parser: argparse.ArgumentParser, hidden: bool = False) -> dict[str, argparse.Action]:
    return {
        o: a
        for a in parser._actions
        for o in a.option_strings
        if o.startswith("--") and (hidden or a.help != argparse.SUPPRESS)
    }


@pytest.mark.parametrize("name", list(PARSERS))
def test_every_help_renders_without_doubled_percent(name):
    # argparse %-formats help= strings but prints description/epilog as written:
    # '%%' belongs in the first and shows up literally in the second
    text = PARSERS[name].format_help()
    assert "%%" not in text, name
    assert "%(" not in text, name


@pytest.mark.parametrize("name", [n for n, p in PARSERS.items() if "--engine" in _options(p)])
def test_every_engine_help_prints_its_default(name):
    action = _options(PARSERS[name])["--engine"]
    shown = re.search(r"\(default: ([^;)]+)", action.help)
    assert shown, f"{name} --engine help has no '(default: ...)': {action.help!r}"
    if action.default is not None:
        assert shown.group(1) == action.default
    else:  # rths study: the study file decides
        assert "study" in shown.group(1)
    assert "(default:" in PARSERS[name].format_help().replace("\n", " ").replace("  ", " ")


def test_engine_defaults_are_the_documented_ones():
    defaults = {
        name: _options(p)["--engine"].default
        for name, p in PARSERS.items()
        if "--engine" in _options(p)
    }
    assert defaults == {
        "rths simulate": "fmu",
        "rths critical-delay": "native",
        "rths delay-sweep": "native",
        "rths study": None,  # the study file's engine, else fmu (also with --scheduler)
        "rths reproduce": "fmu",
    }


ALIASES = [
    # (argv before, old spelling + value, new spelling + value, dest)
    (["simulate", "--motion", "m", "--freq", "2"], ["--case", "linear"], ["--preset", "linear"], "preset"),
    (["critical-delay", "--motion", "m", "--freq", "2"], ["--case", "none"], ["--preset", "none"], "preset"),
    (["assess", "--fit", "f.json"], ["--frequency", "2.5"], ["--freq", "2.5"], "freq"),
    (["simulate", "--motion", "m", "--freq", "2"], ["--fema-normalize"], ["--fema-normalise"], "fema_normalise"),
    (["fit", "d"], ["--out", "x.json"], ["--fit", "x.json"], "fit"),
    (["fmus", "build"], ["--dest", "d"], ["--out", "d"], "out"),
]  # fmt: skip


@pytest.mark.parametrize(("head", "old", "new", "dest"), ALIASES)
def test_old_spellings_still_work_with_a_note(head, old, new, dest, capsys):
    parser = build_parser()
    via_new = parser.parse_args(head + new)
    assert capsys.readouterr().err == ""
    via_old = parser.parse_args(head + old)
    err = capsys.readouterr().err
    assert getattr(via_old, dest) == getattr(via_new, dest)
    assert vars(via_old) == vars(via_new)
    assert err.count("\n") == 1 and "deprecated" in err
    assert old[0] in err and new[0] in err
    # listed in the one table (hidden from --help: test_hidden_aliases_are_not_in_the_help)
    doc = CLI_DOC.read_text()
    command = " ".join(head[:2]) if head[0] == "fmus" else head[0]
    assert f"`{old[0]}`" in doc or f"`{command} {old[0]}" in doc


def test_hidden_aliases_are_not_in_the_help():
    assert "--case" not in PARSERS["rths simulate"].format_help()
    assert "--frequency" not in PARSERS["rths assess"].format_help()
    assert "--fema-normalize" not in PARSERS["rths simulate"].format_help()
    assert "--dest" not in PARSERS["rths fmus build"].format_help()
    fit_help = PARSERS["rths fit"].format_help()
    assert "--fit FITS.json" in fit_help and "--out" not in fit_help


def test_the_one_table_names_every_option():
    doc = CLI_DOC.read_text()
    missing = set()
    for parser in PARSERS.values():
        for option in _options(parser):
            if option in ("--help", "--version"):
                continue
            if f"`{option}`" not in doc and f"`{option} " not in doc:
                missing.add(option)
    # options of a single command, self-explanatory in its --help
    single = {
        "--actuator", "--compensation", "--ci-method", "--confidence", "--coupling",
        "--dry-run", "--ductility", "--experiment", "--for-jacobi", "--force", "--format",
        "--gof", "--group", "--history", "--interpolation", "--json", "--limit",
        "--motion-units", "--name", "--no-progress", "--no-replicates", "--only", "--plot",
        "--probability", "--quick", "--regression", "--resamples", "--scale", "--scale-to-pga",
        "--scale-to-sa", "--scheduler", "--seed", "--set", "--sigma-model", "--studies",
        "--validate",
    }  # fmt: skip
    assert missing <= single, sorted(missing - single)


def test_one_metavar_per_kind_of_value():
    """Delays are DELAY, other durations TIME, output directories DIR, fits files FITS.json."""
    kinds = {
        "--delay": "DELAY",
        "--compensation-delay": "DELAY",
        "--max-delay": "DELAY",
        "--dt": "TIME",
        "--motion-dt": "TIME",
        "--sa-period": "TIME",
        "--out": "DIR",
        "--fit": "FITS.json",
        "--freq": ("HZ", "HZ[,HZ...]"),
    }
    for name, parser in PARSERS.items():
        for option, action in _options(parser).items():
            if option in kinds:
                want = kinds[option]
                assert action.metavar in (want if isinstance(want, tuple) else (want,)), (
                    f"{name} {option}: {action.metavar}"
                )


# --------------------------------------------------------------------------
# The minimal simulate, and the order of the checks
# --------------------------------------------------------------------------
MINIMAL = ["simulate", "--motion", "farfield/2/a", "--freq", "2", "--delay", "2ms"]


def test_the_minimal_simulate_runs_with_the_default_strength(capsys):
    assert main(MINIMAL + ["--engine", "native", "--json"]) == 0
    out = capsys.readouterr()
    assert "--strength-ratio 4" in out.err and "none specimen" in out.err
    default = json.loads(out.out)
    explicit = ["--strength-ratio", f"{DEFAULT_STRENGTH_RATIO:g}", "--engine", "native", "--json"]
    assert main(MINIMAL + explicit) == 0
    out = capsys.readouterr()
    assert out.err == ""  # a strength given: no note
    assert json.loads(out.out) == default
    assert default["strength_ratio"] == DEFAULT_STRENGTH_RATIO
    assert default["stable"] and default["ductility"] > 1  # the default specimen yields


def test_the_minimal_simulate_prints_the_strength_it_used(capsys):
    assert main(MINIMAL + ["--engine", "native"]) == 0
    assert "(elastic peak / 4)" in capsys.readouterr().out


def test_the_default_strength_is_in_the_help():
    action = _options(PARSERS["rths simulate"])["--strength-ratio"]
    assert "R = 4" in action.help


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        # the value errors are reported, not the missing file or the missing strength
        (MINIMAL[:-1] + ["nan"], "--delay"),
        (["simulate", "--motion", "/no/such.AT2", "--freq", "2", "--delay", "nan"], "--delay"),
        (MINIMAL + ["--dt=-1ms", "--motion", "/no/such.AT2"], "--dt must be > 0"),
        (MINIMAL + ["--compensation-delay", "soon"], "--compensation-delay"),
        (
            ["critical-delay", "--motion", "/no/such.AT2", "--freq", "2", "--max-delay", "x"],
            "--max-delay",
        ),
        (["delay-sweep", "--motion", "/no/such.AT2", "--freq", "2,nan"], "--freq"),
        (
            ["fmus", "export-ssp", "x.ssp", "--motion", "/no/such.AT2", "--freq", "2", "--dt", "0"],
            "--dt must be > 0",
        ),  # fmt: skip
        (MINIMAL[:-2] + ["--motion-dt", "fast", "--motion", "/no/such.txt"], "--motion-dt"),
        (["assess", "--fit", "/no/such.json", "--delay", "nan"], "--delay"),
        (["assess", "--fit", "/no/such.json", "--yield-disp", "-1"], "--yield-disp must be > 0"),
        (
            ["assess", "--fit", "/no/such.json", "--delay", "4ms", "--probability", "2"],
            "--probability must be in (0, 1)",
        ),  # fmt: skip
    ],
)
def test_a_bad_value_is_the_error_reported(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    line = [ln for ln in err.splitlines() if "error:" in ln]
    assert len(line) == 1 and message in line[0], err
    assert "such" not in line[0] and "strength" not in line[0]
