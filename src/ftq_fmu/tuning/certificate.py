"""Certificates of the differentiator's gains: what the tuner proved, stored next to each parameter set.

A certificate is a JSON file ``<set>.m<m>.cert.json`` beside the SSV that holds the gains: ``m``,
``mu``, ``alpha``, ``T_max``, ``L``, ``P`` (at that alpha), the solve and check grids, the margin
of the dense check (its unit is a decay rate, like alpha), the noise figure and the integration
method.  ``check`` recomputes the margin from ``P`` and ``L`` alone; ``scaled`` maps a certificate
to another alpha by the problem's scaling invariance (DERIVATION.md, Sec. 5), which keeps it valid.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np

from .lmi import Chain, lambda_max, scale
from .noise import simulated_top_estimate_noise, top_estimate_noise

#: the integration scheme certified gains need at h = 1 ms (DERIVATION.md, Sec. 8)
TUNED_METHOD = "implicit_euler"


def path_for(ssv: str | Path, m: int) -> Path:
    """``ssp/parameters/differentiator.ssv`` -> ``ssp/parameters/differentiator.m4.cert.json``."""
    ssv = Path(ssv)
    return ssv.with_name(f"{ssv.stem}.m{m}.cert.json")


def from_result(result) -> dict:
    """The certificate of a TuneResult."""
    c = asdict(result)
    c["method"] = TUNED_METHOD
    c["check"] = "tuner.dense_check: lambda log-spaced over 24 decades below lambda_max, gamma uniform in gamma^nu, "
    c["check"] += "log-spaced down to 1e-24, and 0; plus the lambda -> 0 limits"
    return c


def dumps(cert: dict) -> str:
    return json.dumps(cert, indent=2) + "\n"


def read(path: str | Path) -> dict:
    return json.loads(Path(path).read_text())


def scaled(cert: dict, alpha: float) -> dict:
    """The certificate mapped to ``alpha``: L_j -> L_j s^j, P -> S P S (S = diag(s^-(j-1))), margin -> s margin,
    T_max -> T_max / s, with s = alpha / cert alpha.  The noise figures are recomputed."""
    s = alpha / cert["alpha"]
    L, P = scale(cert["L"], cert["P"], s)
    L = L.tolist()
    out = dict(cert)
    out.update(
        alpha=float(alpha),
        L=L,
        P=P.tolist(),
        margin=cert["margin"] * s,
        T_max=cert["T_max"] / s,
        lambda_max=lambda_max(P),
        omega=cert.get("omega", 0.0) * s,
        scaled_from=cert["alpha"],
    )
    amp, h = cert.get("noise_amplitude", 1e-3), cert.get("h", 1e-3)
    out["noise_figure"] = top_estimate_noise(L, cert["mu"], amp, h)
    out["noise_rms"] = simulated_top_estimate_noise(L, cert["mu"], amp, h)
    return out


def check(cert: dict, grid: tuple[int, int] = (200, 200)) -> dict:
    """Recompute the dense-check margin of a certificate (at its alpha) on ``grid``."""
    from .tuner import dense_check

    chain = Chain(cert["m"], cert["mu"])
    P, L = np.asarray(cert["P"]), np.asarray(cert["L"])
    margin = dense_check(chain, P, L, cert["alpha"], *grid)
    return {"margin": margin, "relative_margin": margin / cert["alpha"], "grid": list(grid)}
