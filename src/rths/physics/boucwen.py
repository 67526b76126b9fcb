"""The generalized Bouc-Wen specimen: stiffness and strength degradation, pinching.

Model (Baber & Wen 1981, Baber & Noori 1985, pinching of Foliente 1995), in the
*model units* of the parameter tables, where the ultimate hysteretic
displacement is ``z_u = (A / (beta + gamma)) ** (1 / n)``::

    r      = alpha * k * x_m + (1 - alpha) * k * z                       (physical units)
    dz/dt  = h(z) * [A * dx/dt - nu * (beta * |dx/dt| * |z|**(n-1) * z
                                      + gamma * dx/dt * |z|**n)] / eta
    nu     = 1 + delta_nu * eps,      eta = 1 + delta_eta * eps
    deps/dt = (1 - alpha) * omega**2 * z * dx/dt
    h(z)   = 1 - zeta_1 * exp(-(z * sgn(dx/dt) - q * z_u)**2 / zeta_2**2)
    zeta_1 = zeta_s * (1 - exp(-p * eps)),
    zeta_2 = (psi + delta_psi * eps) * (lambda + zeta_1)
    z_u    = [A / (nu * (beta + gamma))] ** (1 / n)

The seed paper prints ``h(z)`` with the exponential in the denominator; that is
a transcription error (it would make h > 1 and the pinching an amplification).
rths uses the standard Baber-Noori/Foliente form above.

Units convention
----------------
A structure with physical yield displacement ``u_y`` [m] maps model
displacement to physical displacement by ``x = x_hat * u_y / z_u``; the
hysteretic variable ``z`` is stored in model units and scaled the same way
when it enters the restoring force. The energy ``eps`` that drives degradation
is evaluated in model units exactly as the seed's eq. (3) writes it
(``energy_normalisation="model"``); ``"dimensionless"`` divides it by
``omega**2 * z_u**2`` instead, which makes degradation independent of the
natural frequency.

Specimen update
---------------
Over one step the actuator moves the specimen linearly from ``x_m,i`` to
``x_m,i+1``, so the sign of the velocity is fixed and the rate equations become
ODEs in displacement, ``dz/dx`` and ``deps/dx``. They are integrated with the
classical fourth-order Runge-Kutta method on sub-steps no longer than
``substep`` (default ``z_u / 100`` in model units): a step of any size, through
yielding or a reversal, stays accurate. The local error is O(h**5) where
the rates are smooth; the kink of ``|z|**n`` at z = 0 (n = 1) costs a few
orders there. The tests bound the error against a 64-times finer integration
at 2e-6 z_u over random paths with increments of up to ~2 z_u (far larger
than the increments of a real test at 1024 Hz).

This module is bundled into the FMUs: it depends only on the standard library
and on :mod:`rths.physics._kernel` and :mod:`rths.errors`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any

from ..errors import RthsInputError, require_finite, require_positive
from ._kernel import kernel

#: Specimen kinds understood by :func:`specimen_step`.
LINEAR = 0
BOUC_WEN = 1


def _parameter(default: float, description: str) -> Any:
    """A field of :class:`BoucWenParameters`: its default and its description."""
    return field(default=default, metadata={"description": description})


@dataclass(frozen=True)
class BoucWenParameters:
    """The 13 parameters of the generalized Bouc-Wen model, in model units.

    The fields, in the order of the seed's Table 1, are the one list of the
    parameters: :data:`PARAMETER_NAMES`, :data:`PARAMETER_DESCRIPTIONS`, the
    packed indices ``P_*`` and the FMU variables derive from them.
    Defaults: the values the seed's Table 2 shares across all its cases.

    Attributes
    ----------
    """

    alpha: float = _parameter(0.01, "Post-yield to elastic stiffness ratio")
    A: float = _parameter(1.0, "Hysteresis amplitude (initial tangent of z(x))")
    beta: float = _parameter(45.0, "Hysteresis shape parameter beta (model units)")
    gamma: float = _parameter(55.0, "Hysteresis shape parameter gamma (model units)")
    n: float = _parameter(2.0, "Sharpness of yield")
    delta_nu: float = _parameter(0.0, "Strength degradation rate per unit energy")
    delta_eta: float = _parameter(0.0, "Stiffness degradation rate per unit energy")
    p: float = _parameter(0.0, "Pinching: growth rate of the slip with energy")
    q: float = _parameter(0.15, "Pinching: fraction of z_u at which pinching is centred")
    zeta_s: float = _parameter(0.9, "Pinching: total slip (0 turns pinching off)")
    psi: float = _parameter(0.1, "Pinching spread")
    delta_psi: float = _parameter(0.005, "Growth rate of the pinching spread with energy")
    lambda_: float = _parameter(0.5, "Coupling of the pinching spread to the slip")

    @property
    def ultimate_displacement(self) -> float:
        """z_u = (A / (beta + gamma)) ** (1 / n), in model units."""
        try:
            zu = (self.A / (self.beta + self.gamma)) ** (1.0 / self.n)
        except (OverflowError, ZeroDivisionError):
            zu = math.inf
        if not (0.0 < zu < math.inf):
            raise RthsInputError(
                f"z_u = (A / (beta + gamma)) ** (1 / n) is not a finite positive number for "
                f"A={self.A:g}, beta={self.beta:g}, gamma={self.gamma:g}, n={self.n:g}"
            )
        return zu

    def with_overrides(self, overrides: dict[str, float] | None) -> BoucWenParameters:
        """Return a copy with some parameters replaced (``lambda`` means ``lambda_``)."""
        if not overrides:
            return self
        clean = {}
        for name, value in overrides.items():
            key = "lambda_" if name == "lambda" else name
            if key not in PARAMETER_NAMES:
                raise RthsInputError(
                    f"unknown Bouc-Wen parameter {name!r}; known: {', '.join(PARAMETER_NAMES)}"
                )
            clean[key] = require_finite(name, value)
        return replace(self, **clean)

    def validate(self) -> BoucWenParameters:
        """Raise :class:`RthsInputError` naming the first parameter out of range."""
        for f in fields(self):
            require_finite(f.name, getattr(self, f.name))
        if not 0.0 <= self.alpha < 1.0:
            raise RthsInputError(f"alpha must be in [0, 1), got {self.alpha}")
        require_positive("A", self.A)
        require_positive("n", self.n)
        if self.beta + self.gamma <= 0.0:
            raise RthsInputError(
                f"beta + gamma must be > 0 (got beta={self.beta}, gamma={self.gamma}): "
                "otherwise the hysteretic displacement has no bound"
            )
        for name in ("delta_nu", "delta_eta", "p", "zeta_s", "delta_psi"):
            if getattr(self, name) < 0.0:
                raise RthsInputError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.zeta_s >= 1.0:
            raise RthsInputError(f"zeta_s must be < 1 (h(z) would change sign), got {self.zeta_s}")
        self.ultimate_displacement  # noqa: B018 - raises when z_u is not finite
        if self.zeta_s > 0.0:
            require_positive("psi (needed when zeta_s > 0)", self.psi)
            if self.lambda_ < 0.0:
                raise RthsInputError(f"lambda_ must be >= 0, got {self.lambda_}")
        return self


#: Parameter names, in the order of the seed's Table 1 (the dataclass fields).
PARAMETER_NAMES: tuple[str, ...] = tuple(f.name for f in fields(BoucWenParameters))

#: One line per parameter (the fields' metadata): the FMU variables' descriptions.
PARAMETER_DESCRIPTIONS: dict[str, str] = {
    f.name: f.metadata["description"] for f in fields(BoucWenParameters)
}

if BoucWenParameters.__doc__:  # the Attributes section, from the same fields (None with -OO)
    BoucWenParameters.__doc__ = BoucWenParameters.__doc__.rstrip(" ") + "".join(
        f"    {name} : float\n        {text}.\n" for name, text in PARAMETER_DESCRIPTIONS.items()
    )


def _index(name: str) -> int:
    """The position of parameter ``name`` in the packed tuple (its field's position)."""
    return PARAMETER_NAMES.index(name)  # ValueError at import if a field is renamed


# Indices into the packed parameter tuple (see :func:`pack`): the 13
# parameters in PARAMETER_NAMES order, then k [N/m], u_y / z_u [m per model
# unit], the energy coefficient c_eps, the longest RK4 sub-step (model units)
# and the kind (LINEAR, BOUC_WEN). numba reads these module-level ints as
# compile-time constants, hence names rather than a lookup in the kernels.
P_ALPHA = _index("alpha")
P_A = _index("A")
P_BETA = _index("beta")
P_GAMMA = _index("gamma")
P_N = _index("n")
P_DELTA_NU = _index("delta_nu")
P_DELTA_ETA = _index("delta_eta")
P_P = _index("p")
P_Q = _index("q")
P_ZETA_S = _index("zeta_s")
P_PSI = _index("psi")
P_DELTA_PSI = _index("delta_psi")
P_LAMBDA = _index("lambda_")
P_STIFFNESS, P_SCALE, P_ENERGY_COEFFICIENT, P_SUBSTEP, P_KIND = range(
    len(PARAMETER_NAMES), len(PARAMETER_NAMES) + 5
)
PACKED_SIZE = len(PARAMETER_NAMES) + 5


_TABLE2 = BoucWenParameters()

#: The seven cases of the seed's Table 2, exactly (model units):
#: A = 1, beta = 45, gamma = 55, n = 2 (so z_u = (A / (beta + gamma)) ** (1 / n)
#: = 0.1), alpha = 0.01, p = 0, q = 0.15, zeta_s = 0.9, psi = 0.1,
#: delta_psi = 0.005, lambda = 0.5 in every case; stiffness degradation
#: delta_eta = 2 / 6 / 9 and strength degradation delta_nu = 1 / 4 / 7 for
#: slight / moderate / significant. With p = 0 the slip zeta_1 stays 0, so no
#: Table-2 case pinches. ``linear`` is not a Bouc-Wen case: the specimen is the
#: elastic spring k*x_m.
PRESETS: dict[str, BoucWenParameters | None] = {
    "linear": None,
    "none": _TABLE2,
    "stiffness-slight": replace(_TABLE2, delta_eta=2.0),
    "stiffness-moderate": replace(_TABLE2, delta_eta=6.0),
    "stiffness-significant": replace(_TABLE2, delta_eta=9.0),
    "strength-slight": replace(_TABLE2, delta_nu=1.0),
    "strength-moderate": replace(_TABLE2, delta_nu=4.0),
    "strength-significant": replace(_TABLE2, delta_nu=7.0),
}

ENERGY_NORMALISATIONS = ("model", "dimensionless")


def preset_parameters(preset: str, overrides: dict[str, float] | None = None):
    """Parameters of a preset with overrides applied, validated.

    Returns ``None`` for the ``linear`` preset (overrides are then an error).
    """
    if preset not in PRESETS:
        raise RthsInputError(f"unknown preset {preset!r}; known: {', '.join(PRESETS)}")
    base = PRESETS[preset]
    if base is None:
        if overrides:
            raise RthsInputError(
                f"the linear preset has no Bouc-Wen parameters to override ({', '.join(overrides)})"
            )
        return None
    return base.with_overrides(overrides).validate()


def pack(
    parameters: BoucWenParameters | None,
    stiffness: float,
    omega: float,
    yield_displacement: float,
    energy_normalisation: str = "model",
    substep: float | None = None,
) -> tuple:
    """Pack a specimen into the flat parameter tuple the kernels read.

    Parameters
    ----------
    parameters : BoucWenParameters or None
        Bouc-Wen parameters; ``None`` for the linear specimen ``r = k x_m``.
    stiffness : float
        Initial stiffness k [N/m].
    omega : float
        Natural circular frequency [rad/s] entering the energy ``eps``.
    yield_displacement : float
        Physical yield displacement u_y [m], mapped onto z_u.
    energy_normalisation : {"model", "dimensionless"}
        See the module docstring.
    substep : float, optional
        Longest Runge-Kutta sub-step in model units (default z_u / 100).
    """
    k = require_positive("stiffness", stiffness)
    if parameters is None:
        values = [0.0] * PACKED_SIZE
        values[P_ALPHA] = 1.0
        values[P_STIFFNESS] = k
        values[P_SCALE] = 1.0
        values[P_SUBSTEP] = 1.0
        values[P_KIND] = float(LINEAR)
        return tuple(values)
    parameters.validate()
    omega = require_positive("omega", omega)
    uy = require_positive("yield displacement", yield_displacement)
    zu = parameters.ultimate_displacement
    if energy_normalisation == "model":
        ceps = (1.0 - parameters.alpha) * omega * omega
    elif energy_normalisation == "dimensionless":
        ceps = (1.0 - parameters.alpha) / (zu * zu)
    else:
        raise RthsInputError(
            f"energy normalisation must be one of {ENERGY_NORMALISATIONS}, "
            f"got {energy_normalisation!r}"
        )
    hmax = zu / 100.0 if substep is None else require_positive("substep", substep)
    values = [float(getattr(parameters, name)) for name in PARAMETER_NAMES]
    values += [k, uy / zu, ceps, hmax, float(BOUC_WEN)]
    return tuple(values)


@kernel
def rates(P, z, eps, sgn):
    """dz/dx and deps/dx (model units) for a velocity of sign ``sgn``."""
    A = P[P_A]
    beta = P[P_BETA]
    gamma = P[P_GAMMA]
    n = P[P_N]
    nu = 1.0 + P[P_DELTA_NU] * eps
    eta = 1.0 + P[P_DELTA_ETA] * eps
    # pow() is half the cost of a step; n = 2 (every Table-2 preset) and n = 1
    # have exact cheap forms
    za = abs(z)
    if n == 2.0:
        zabs_n = za * za
    elif n == 1.0:
        zabs_n = za
    else:
        zabs_n = za**n
    # beta*|x'|*|z|^(n-1)*z written as sgn*beta*sign(z)*|z|^n: no 0**(n-1) for n < 1
    zsigned_n = zabs_n if z >= 0.0 else -zabs_n
    dzdx = A - nu * (beta * sgn * zsigned_n + gamma * zabs_n)
    zeta_s = P[P_ZETA_S]
    # p = 0 (every Table-2 preset) keeps the slip zeta_1 = 0, so h(z) = 1 exactly
    if zeta_s > 0.0 and P[P_P] != 0.0:
        zeta1 = zeta_s * (1.0 - math.exp(-P[P_P] * eps))
        zeta2 = (P[P_PSI] + P[P_DELTA_PSI] * eps) * (P[P_LAMBDA] + zeta1)
        zu = (A / (nu * (beta + gamma))) ** (1.0 / n)
        u = (z * sgn - P[P_Q] * zu) / zeta2
        dzdx *= 1.0 - zeta1 * math.exp(-u * u)
    dzdx /= eta
    return dzdx, P[P_ENERGY_COEFFICIENT] * z


@kernel
def hysteresis_update(P, z, eps, dx):
    """Advance (z, eps) over a model-unit displacement increment ``dx`` (RK4 sub-steps)."""
    if dx == 0.0:
        return z, eps
    sgn = 1.0 if dx > 0.0 else -1.0
    nsub = int(math.ceil(abs(dx) / P[P_SUBSTEP]))
    if nsub < 1:
        nsub = 1
    h = dx / nsub
    for _ in range(nsub):
        k1z, k1e = rates(P, z, eps, sgn)
        k2z, k2e = rates(P, z + 0.5 * h * k1z, eps + 0.5 * h * k1e, sgn)
        k3z, k3e = rates(P, z + 0.5 * h * k2z, eps + 0.5 * h * k2e, sgn)
        k4z, k4e = rates(P, z + h * k3z, eps + h * k3e, sgn)
        z += h * (k1z + 2.0 * k2z + 2.0 * k3z + k4z) / 6.0
        eps += h * (k1e + 2.0 * k2e + 2.0 * k3e + k4e) / 6.0
    return z, eps


@kernel
def specimen_step(P, z, eps, xm_old, xm_new):
    """Restoring force of the specimen after the actuator moves it to ``xm_new``.

    Parameters
    ----------
    P : sequence of float
        Packed parameters from :func:`pack`.
    z, eps : float
        Hysteretic displacement and energy, model units, at ``xm_old``.
    xm_old, xm_new : float
        Measured (imposed) displacement before and after the step [m].

    Returns
    -------
    r, z, eps : float
        Restoring force [N] and the updated hysteretic state.
    """
    k = P[P_STIFFNESS]
    if P[P_KIND] == 0.0:  # linear specimen
        return k * xm_new, z, eps
    scale = P[P_SCALE]
    z, eps = hysteresis_update(P, z, eps, (xm_new - xm_old) / scale)
    alpha = P[P_ALPHA]
    r = alpha * k * xm_new + (1.0 - alpha) * k * scale * z
    return r, z, eps


def hysteretic_energy(P, eps: float) -> float:
    """Energy dissipated-and-stored by the hysteretic spring [J] from ``eps``.

    ``E = (1 - alpha) k s**2 * integral(z dx)`` in model units with
    ``s = u_y / z_u``, and ``eps = c_eps * integral(z dx)``.
    """
    if P[P_KIND] == 0.0 or P[P_ENERGY_COEFFICIENT] == 0.0:
        return 0.0
    alpha, k, scale, ceps = P[P_ALPHA], P[P_STIFFNESS], P[P_SCALE], P[P_ENERGY_COEFFICIENT]
    return (1.0 - alpha) * k * scale * scale * eps / ceps
