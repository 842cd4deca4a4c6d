"""Statistical checks for samplers and estimators, usable inside pytest.

- `chi2_test(samples, pdf, domain)`: chi-square goodness of fit of samples against their pdf.
- `pdf_normalization(pdf, domain)`: the pdf integrates to 1.
- `inverse_roundtrip(warp, inverse, ...)`: inverse(warp(u)) == u.
- `unbiasedness(estimator, truth)`: z-test of an estimate against a known value, and the
  honesty of its standard errors over independent replicates.
- `white_furnace(render, albedo=, emission=, max_depth=)`: the furnace test of a renderer.
- `support_coverage(f, proposal, domain)`: the proposal's pdf is nonzero wherever f is (an
  importance-sampling proposal that misses part of f's support gives a confident wrong answer).

Each returns a frozen result with `passed`, a one-line `message` and (where meaningful)
`statistic` and `p_value`; `bool(result)` is `result.passed` and `result.check()` raises
`AssertionError(message)` on failure. Statistics run on the host in float64 around vmapped,
jitted JAX evaluations; the checks themselves are not meant to be jitted.
"""

from ._testing import integrands as integrands
from ._testing._chi2 import ChiSquareResult as ChiSquareResult
from ._testing._chi2 import chi2_test as chi2_test
from ._testing._domains import AbstractDomain as AbstractDomain
from ._testing._domains import BoxDomain as BoxDomain
from ._testing._domains import SphericalDomain as SphericalDomain
from ._testing._furnace import white_furnace as white_furnace
from ._testing._furnace import white_furnace_radiance as white_furnace_radiance
from ._testing._integral import IntegralResult as IntegralResult
from ._testing._integral import NormalizationResult as NormalizationResult
from ._testing._integral import pdf_integral as pdf_integral
from ._testing._integral import pdf_normalization as pdf_normalization
from ._testing._result import CheckResult as CheckResult
from ._testing._round_trip import RoundTripResult as RoundTripResult
from ._testing._round_trip import inverse_roundtrip as inverse_roundtrip
from ._testing._round_trip import round_trip_error as round_trip_error
from ._testing._statistics import chi_square_survival as chi_square_survival
from ._testing._statistics import sidak_significance as sidak_significance
from ._testing._support import SupportResult as SupportResult
from ._testing._support import support_coverage as support_coverage
from ._testing._unbiased import UnbiasednessResult as UnbiasednessResult
from ._testing._unbiased import unbiasedness as unbiasedness

__all__ = [
    "AbstractDomain",
    "BoxDomain",
    "CheckResult",
    "ChiSquareResult",
    "IntegralResult",
    "NormalizationResult",
    "RoundTripResult",
    "SphericalDomain",
    "SupportResult",
    "UnbiasednessResult",
    "chi2_test",
    "chi_square_survival",
    "integrands",
    "inverse_roundtrip",
    "pdf_integral",
    "pdf_normalization",
    "round_trip_error",
    "sidak_significance",
    "support_coverage",
    "unbiasedness",
    "white_furnace",
    "white_furnace_radiance",
]
