"""Results that must be refused: a step that cannot resolve the structure, a
step coarser than the record, an absurd ground acceleration, a delay beyond the
one delay rule. Each class is refused by the library (so studies and the Python
API get it) and, on the command line, with a message naming the options.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from rths import motions
from rths.batch.study import parse_study
from rths.cli import main
from rths.errors import MAX_DELAY, RthsInputError, require_delay
from rths.motions import MAX_PGA_G, MAX_UNDERSAMPLING, G, Motion
from rths.physics import integrators
from rths.physics.actuators import Actuator
from rths.simulation.criticaldelay import find_critical_delays, max_error_curve
from rths.simulation.run import Specimen, Structure, prepare, simulate, simulate_acceleration
from rths.stats.reliability import assess
from rths.units import parse_time_range

DT = integrators.DEFAULT_DT
SIM = ["simulate", "--motion", "farfield/2/a", "--engine", "native"]


def _fails(capsys, argv, *needles):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err  # one line, no traceback
    for needle in needles:
        assert needle in err, err
    return err


def _motion(dt=0.001, n=2000, peak_g=0.3):
    t = np.arange(n) * dt
    acc = peak_g * G * np.sin(2 * np.pi * 2.0 * t) * np.exp(-t)
    return Motion("synthetic", dt, acc, {"scale": 1.0})


# --------------------------------------------------------------- step vs frequency
@pytest.mark.parametrize("integrator", list(integrators.INTEGRATORS))
def test_resolution_bound_is_omega_dt_one(integrator):
    f_edge = integrators.MAX_OMEGA_DT / (2 * math.pi * DT)
    assert integrators.check_resolution(integrator, DT, 0.99 * f_edge) <= 1.0
    integrators.pack(integrator, DT, 0.99 * f_edge, 0.02, 1.0)
    with pytest.raises(RthsInputError, match=r"omega\*dt = 1\.01"):
        integrators.pack(integrator, DT, 1.01 * f_edge, 0.02, 1.0)
    with pytest.raises(RthsInputError) as info:
        integrators.check_resolution(integrator, DT, 3.0 / (2 * math.pi * DT))
    # the explicit schemes also say they are unstable there
    assert ("unstable" in str(info.value)) == (integrator != "CR")


def test_unresolvable_frequency_is_refused_by_the_api():
    ag = np.sin(np.arange(200) * 0.05)
    with pytest.raises(RthsInputError, match=r"natural frequency = 1e\+06 Hz with dt"):
        prepare(ag, DT, Structure(1e6), Specimen("linear"))


def test_unresolvable_frequency_names_freq_and_dt_on_the_command_line(capsys):
    # the case: it used to print ductility 0.035 and "stable yes"
    argv = [*SIM, "--freq", "1e6", "--strength-ratio", "4"]
    _fails(capsys, argv, "--freq = 1e+06 Hz", "--dt = 0.000976562 s", "omega*dt")
    _fails(capsys, [*SIM, "--freq", "20", "--dt", "0.01", "--preset", "linear"], "--freq", "--dt")
    sweep = ["delay-sweep", "--motion", "farfield/2/a", "--preset", "linear", "--freq", "1,1e6"]
    _fails(capsys, sweep, "--freq = 1e+06 Hz")
    crit = ["critical-delay", "--motion", "farfield/2/a", "--preset", "linear", "--freq", "1e6"]
    _fails(capsys, crit, "--freq", "--dt")


def test_unresolvable_frequency_is_refused_in_a_study_file():
    text = 'motions = ["farfield/2"]\nfrequencies = [1.0, 500.0]\npresets = ["linear"]\n'
    with pytest.raises(RthsInputError, match=r"frequencies: frequencies = 500 Hz with dt"):
        parse_study(text, "s.toml")
    parse_study(text.replace("500.0", "100.0"), "s.toml")  # omega*dt = 0.61


# --------------------------------------------------------------- step vs record
def test_a_step_coarser_than_twice_the_record_step_is_refused():
    m = _motion(dt=0.001)
    m.resampled(MAX_UNDERSAMPLING * m.dt)  # at the bound: allowed
    with pytest.raises(RthsInputError, match=r"dt = 0.005 s under-samples synthetic"):
        m.resampled(0.005)
    with pytest.raises(RthsInputError, match="under-samples"):
        simulate(m, Structure(1.0), Specimen("linear"), Actuator(), dt=0.005)


def test_undersampling_names_dt_on_the_command_line(tmp_path, capsys):
    path = tmp_path / "rec.csv"
    motions.write_text(_motion(dt=0.001), path)
    base = [*SIM[:1], "--motion", str(path), "--engine", "native", "--freq", "1"]
    base += ["--preset", "linear"]
    _fails(capsys, [*base, "--dt", "5ms"], "--dt = 0.005 s under-samples", "record step 0.001 s")
    # up to 2 record steps: a note, and the run
    assert main([*base, "--dt", "2ms", "--json"]) == 0
    assert "under-sampled" in capsys.readouterr().err
    # the case, --dt 10s on a 0.01 s record, is refused (here for both reasons)
    _fails(capsys, [*SIM, "--freq", "1", "--preset", "linear", "--dt", "10s"], "--dt")


def test_undersampling_of_a_builtin_record_is_refused_in_a_study_file():
    text = 'motions = ["farfield/1/a"]\nfrequencies = [1.0]\npresets = ["linear"]\ndt = 0.03\n'
    with pytest.raises(RthsInputError, match=r"dt: 0.03 s under-samples farfield/1/a"):
        parse_study(text, "s.toml")
    parse_study(text.replace("0.03", "0.02"), "s.toml")  # 2 record steps of 0.01 s


# --------------------------------------------------------------- accelerations
def test_absurd_accelerations_are_refused():
    with pytest.raises(
        RthsInputError, match=r"synthetic: peak ground acceleration \S+e\+299 g is above the 100 g"
    ):
        _motion(peak_g=1e300)
    m = _motion(peak_g=0.5)
    m.scaled(MAX_PGA_G / 0.5 * 0.999)
    with pytest.raises(RthsInputError, match=r"synthetic: scale factor 1e\+300 gives a peak"):
        m.scaled(1e300)
    with pytest.raises(RthsInputError, match=r"above the 100 g"):
        simulate_acceleration(np.array([0.0, 1e4 * G]), DT, Structure(1.0), Specimen(), Actuator())


def test_absurd_scale_names_the_motion_on_the_command_line(capsys):
    _fails(capsys, [*SIM, "--freq", "1", "--preset", "linear", "--scale", "1e300"], "farfield/2/a")
    _fails(capsys, [*SIM, "--freq", "1", "--preset", "linear", "--scale-to-pga", "1e6"], "100 g")


# --------------------------------------------------------------- one delay rule
@pytest.mark.parametrize("bad", [math.nan, math.inf, -1e-3, 1.5, 1e9])
def test_the_delay_rule(bad):
    with pytest.raises(RthsInputError, match="^d "):
        require_delay("d", bad)
    assert require_delay("d", MAX_DELAY) == MAX_DELAY
    assert require_delay("d", 0.0) == 0.0
    with pytest.raises(RthsInputError, match="must be > 0"):
        require_delay("d", 0.0, positive=True)


def test_every_library_entry_applies_the_delay_rule():
    prepared = prepare(np.sin(np.arange(300) * 0.05), DT, Structure(1.0), Specimen("linear"))
    with pytest.raises(RthsInputError, match="max delay = 1e\\+06 s is longer than 1 s"):
        find_critical_delays(prepared, Actuator(), [10.0], max_delay=1e6)
    with pytest.raises(RthsInputError, match="delay = 2 s is longer"):
        max_error_curve(prepared, Actuator(), [0.001, 2.0])
    with pytest.raises(RthsInputError, match="compensation delay = 5 s is longer"):
        Actuator(0.002, compensation="inverse", compensation_delay=5.0).validate()
    with pytest.raises(RthsInputError, match="delay = 1e\\+09 s is longer"):
        assess({}, 1e9)


@pytest.mark.parametrize(
    "line, key",
    [
        ("max_delay = 1e6", "max_delay"),
        ('probe_delays = ["5ms", "2s"]', r"probe_delays\[1\]"),
        ('search_grid = ["2ms", "3s"]', r"search_grid\[1\]"),
        (
            '[[actuators]]\ncompensation = "inverse"\ncompensation_delay = "5s"',
            "compensation_delay",
        ),
    ],
)
def test_study_delays_follow_the_rule(line, key):
    text = f'motions = ["farfield/2"]\nfrequencies = [1.0]\npresets = ["linear"]\n{line}\n'
    with pytest.raises(RthsInputError, match=rf"{key}.*longer than 1 s"):
        parse_study(text, "s.toml")


def test_command_line_delays_follow_the_rule(capsys):
    lin = ["--motion", "farfield/2/a", "--freq", "1", "--preset", "linear"]
    _fails(capsys, [*SIM, "--freq", "1", "--preset", "linear", "--delay", "2"], "--delay = 2 s")
    comp = [*SIM, "--freq", "1", "--preset", "linear", "--compensation", "inverse"]
    _fails(capsys, [*comp, "--compensation-delay", "5"], "--compensation-delay = 5 s")
    _fails(capsys, ["critical-delay", *lin, "--max-delay", "1e6"], "--max-delay = 1e+06 s")
    _fails(capsys, ["delay-sweep", *lin, "--delays", "0,2"], "--delays = 2 s")


def test_a_range_cannot_expand_without_bound():
    assert len(parse_time_range("0:20ms:0.5ms", "--delays")) == 41
    with pytest.raises(RthsInputError, match="at most 100000"):
        parse_time_range("0:100:0.5ms", "--delays")
