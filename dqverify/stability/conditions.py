"""``dqverify conditions SPEC``: the δ-GAS certificate and Theorems 1–2, without an abstraction.

The certificate is searched and proven on the spec's state box for the points of its input
lattice (:mod:`dqverify.stability.lyapunov`). Theorem 1 is checked for every region of a dynamic spec
(μ_i, η_i = η₀ μ_i/μ₀) or for the single region (μ₀, η₀) of a uniform one; Theorem 2 gives the
number of net expansions condition (18) admits.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from ..checks.rate_check import sample_rate
from ..errors import ResourceLimit, SoundnessAlarm
from ..symbolic import input_lattice
from .lyapunov import Certificate, Theorem1Check, Theorem2Check, certify, theorem1, theorem2

__all__ = ["ConditionsResult", "check_conditions_of", "certificate_of",
           "MAX_CERTIFICATE_INPUTS"]


@dataclass(frozen=True)
class ConditionsResult:
    """The δ-GAS ``certificate`` (with its independent ``sampled_check`` when proven) and,
    for a problem with conditions, Theorems 1-2 at precision ``epsilon``;
    ``bisimulation_certified`` when the certificate is proven and Theorem 1 holds."""

    certificate: Certificate
    sampled_check: dict | None
    theorem1: Theorem1Check | None
    theorem2: Theorem2Check | None
    epsilon: float | None
    seconds: float
    bisimulation_certified: bool

    def to_dict(self) -> dict:
        cert = self.certificate.to_dict()
        if self.sampled_check is not None:
            cert["sampled_check"] = self.sampled_check
        out = {"certificate": cert}
        if self.theorem1 is not None:
            out.update(theorem1=self.theorem1.to_dict(), theorem2=self.theorem2.to_dict(),
                       epsilon=self.epsilon)
        out.update(seconds=self.seconds, bisimulation_certified=self.bisimulation_certified)
        return out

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


def check_conditions_of(problem, regions=None, cert=None) -> ConditionsResult:
    """Certificate and theorem margins of ``problem`` (regions: list of (mu_i, eta_i));
    ``cert`` reuses a certificate already found and proven."""
    t0 = time.perf_counter()
    cert = certificate_of(problem) if cert is None else cert
    sampled = t1 = t2 = eps = None
    if cert.proven:  # re-checked at sampled points by independent formulas before any use
        chk = sample_rate(problem.system, cert, problem.state_lower, problem.state_upper,
                          input_lattice(problem), tau=problem.tau)
        sampled = {k: chk[k] for k in ("points", "worst", "holds")}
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
        t1 = theorem1(cert, c.epsilon, problem.tau, c.Lambda, regs)
        t2 = theorem2(cert, c.epsilon, problem.tau, c.Lambda, c.mu0, c.eta0, c.omega_in,
                      c.omega_out)
        eps = c.epsilon
    elif c is not None:
        why = f"not checked: no proven δ-GAS certificate ({cert.reason})"
        t1 = Theorem1Check(checked=False, holds=False, reason=why)
        t2 = Theorem2Check(checked=False, holds=False, reason=why)
        eps = c.epsilon
    return ConditionsResult(cert, sampled, t1, t2, eps, round(time.perf_counter() - t0, 6),
                            bool(cert.proven and t1 is not None and t1.holds))
