"""``dqverify conditions SPEC``: the δ-GAS certificate and Theorems 1–2, without an abstraction.

The certificate is searched and proven on the spec's state box for the points of its input
lattice (:mod:`dqverify.stability.lyapunov`). Theorem 1 is checked for every region of a dynamic spec
(μ_i, η_i = η₀ μ_i/μ₀) or for the single region (μ₀, η₀) of a uniform one; Theorem 2 gives the
number of net expansions condition (18) admits.
"""

from __future__ import annotations

import time

from ..checks.rate_check import sample_rate
from ..errors import ResourceLimit, SoundnessAlarm
from ..symbolic import input_lattice
from .lyapunov import certify, theorem1, theorem2

__all__ = ["check_conditions_of", "certificate_of", "MAX_CERTIFICATE_INPUTS"]

#: most input values the certificate search and proof take (each is checked on its own)
MAX_CERTIFICATE_INPUTS = 10_000


def certificate_of(problem):
    """The δ-GAS certificate of ``problem``'s system on its state box (found, then proven)."""
    U = input_lattice(problem)
    if len(U) > MAX_CERTIFICATE_INPUTS:
        raise ResourceLimit(f"the δ-GAS certificate is searched and proven input by input: "
                            f"{len(U):,} inputs is more than {MAX_CERTIFICATE_INPUTS:,}; coarsen "
                            "the input grid", file=problem.file, key="input_space.eta")
    o = problem.certificate_options
    return certify(problem.system, problem.state_lower, problem.state_upper, U, tau=problem.tau,
                   metric=o.metric, P=o.P, weights=o.weights, kappa=o.kappa,
                   max_boxes=o.max_boxes, max_depth=o.max_depth)


def check_conditions_of(problem, regions=None, cert=None) -> dict:
    """Certificate and theorem margins of ``problem`` (regions: list of (mu_i, eta_i));
    ``cert`` reuses a certificate already found and proven."""
    t0 = time.perf_counter()
    cert = certificate_of(problem) if cert is None else cert
    out = {"certificate": cert.to_dict()}
    if cert.proven:  # re-checked at sampled points by independent formulas before any use
        chk = sample_rate(problem.system, cert, problem.state_lower, problem.state_upper,
                          input_lattice(problem))
        out["certificate"]["sampled_check"] = {k: chk[k] for k in ("points", "worst", "holds")}
        if not chk["holds"]:
            ce = chk["counterexample"]
            raise SoundnessAlarm(
                f"the proven rate κ = {cert.kappa:.6g} is refuted: at x = {ce['x']}, u = "
                f"{ce['u']} the matrix measure of the {cert.metric} metric is "
                f"{ce['measure']:.6g} > -κ ({chk['points']} sampled points)",
                file=problem.file, key="conditions", check="certificate sampling")
    c = problem.conditions
    if c is not None and cert.proven:
        regs = regions or [(c.mu0, c.eta0)]
        out["theorem1"] = theorem1(cert, c.epsilon, problem.tau, c.Lambda, regs)
        out["theorem2"] = theorem2(cert, c.epsilon, problem.tau, c.Lambda, c.mu0, c.eta0,
                                   c.omega_in, c.omega_out)
        out["epsilon"] = c.epsilon
    elif c is not None:
        why = f"not checked: no proven δ-GAS certificate ({cert.reason})"
        out["theorem1"] = {"checked": False, "holds": False, "reason": why}
        out["theorem2"] = {"checked": False, "holds": False, "reason": why}
        out["epsilon"] = c.epsilon
    out["seconds"] = round(time.perf_counter() - t0, 6)
    out["bisimulation_certified"] = bool(cert.proven and out.get("theorem1", {}).get("holds"))
    return out
