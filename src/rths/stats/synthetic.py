"""Synthetic results tables with a known lognormal law, for tests and examples."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd

from .. import __version__

__all__ = ["make_synthetic_results"]


def make_synthetic_results(
    *,
    n_records: int = 22,
    mu: float = math.log(0.02),
    sigma: float = 0.5,
    rho: float = 0.5,
    censor_at_s: float | None = None,
    ductility_slope: float = 0.0,
    frequencies: Sequence[float] = (1.0,),
    presets: Sequence[str] = ("moderate",),
    target_pct: float = 10.0,
    n_errors: int = 0,
    seed: int = 0,
) -> pd.DataFrame:
    """A synthetic ``results.parquet`` table with a known lognormal law.

    For every record ``r`` (components a and b), frequency and preset:
    ``ln tau = mu + ductility_slope * ln(ductility) + sigma * (sqrt(rho) Z_r +
    sqrt(1 - rho) E)`` with independent standard normals, so ``rho`` is the
    correlation within a record and, for ``ductility_slope == 0``, ``ln tau ~
    N(mu, sigma**2)``. Ductility demands are lognormal around 2.5. Delays above
    ``censor_at_s`` are right-censored at it. The last ``n_errors`` rows get
    ``status == "error"``.

    Returns
    -------
    DataFrame
        Columns of the batch study's results table.
    """
    rng = np.random.default_rng(seed)
    recs = []
    for r in range(1, n_records + 1):
        zr = rng.standard_normal()
        for freq in frequencies:
            for preset in presets:
                for comp in ("a", "b"):
                    duct = float(np.exp(math.log(2.5) + 0.6 * rng.standard_normal()))
                    eps = math.sqrt(rho) * zr + math.sqrt(1 - rho) * rng.standard_normal()
                    lt = mu + ductility_slope * math.log(duct) + sigma * eps
                    recs.append((r, comp, float(freq), str(preset), duct, math.exp(lt)))
    rows = []
    for k, (r, comp, freq, preset, duct, tau) in enumerate(recs):
        cens = censor_at_s is not None and tau > censor_at_s
        rows.append(
            {
                "task_id": f"t{k:05d}",
                "record_id": f"farfield/{r}/{comp}",
                "record": r,
                "component": comp,
                "event": f"event {r}",
                "station": f"station {r}{comp}",
                "pga_g": 0.3 + 0.01 * r,
                "natural_frequency": freq,
                "damping_ratio": 0.05,
                "preset": preset,
                "scale": 1.0,
                "yield_displacement": 0.01,
                "strength_ratio": math.nan,
                "actuator": "delay",
                "integrator": "newmark",
                "dt": 1.0 / 1024,
                "target_pct": float(target_pct),
                "critical_delay_s": float(censor_at_s) if cens else tau,
                "censored": bool(cens),
                "ductility": duct,
                "ductility_at_critical": duct * 1.05,
                "status": "ok",
                "error": None,
                "engine": "native",
                "rths_version": __version__,
            }
        )
    df = pd.DataFrame(rows)
    if n_errors:
        idx = df.index[-n_errors:]
        df.loc[idx, "status"] = "error"
        df.loc[idx, "error"] = "synthetic failure"
        df.loc[idx, "critical_delay_s"] = math.nan
    return df
