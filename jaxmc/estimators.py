"""Estimates with their error, and estimators as composable pure functions of uniforms `u`.

A `Contribution` is a primary estimator (a function of `dimension` uniforms whose expectation is
the integral); the functions here build contributions from integrands and distributions and
from other contributions, and average them into an `Estimate`.
"""

from ._estimators._contribution import Contribution as Contribution
from ._estimators._contribution import as_contribution as as_contribution
from ._estimators._contribution import checked as checked
from ._estimators._contribution import estimate as estimate
from ._estimators._contribution import estimate_replicates as estimate_replicates
from ._estimators._contribution import importance_sampling as importance_sampling
from ._estimators._estimate import Estimate as Estimate
from ._estimators._estimate import combine as combine
from ._estimators._estimate import empty_estimate as empty_estimate
from ._estimators._estimate import from_contributions as from_contributions
from ._estimators._estimate import from_replicates as from_replicates
from ._estimators._estimate import student_t_quantile as student_t_quantile
from ._estimators._variance_reduction import antithetic as antithetic
from ._estimators._variance_reduction import control_variate as control_variate
from ._estimators._variance_reduction import estimate_control_variate as estimate_control_variate
from ._estimators._variance_reduction import mis_weights as mis_weights
from ._estimators._variance_reduction import (
    multiple_importance_sampling as multiple_importance_sampling,
)
from ._estimators._variance_reduction import one_sample_mis as one_sample_mis
from ._estimators._variance_reduction import russian_roulette as russian_roulette
from ._estimators._variance_reduction import splitting as splitting
from ._estimators._variance_reduction import stratify as stratify

__all__ = [
    "Contribution",
    "Estimate",
    "antithetic",
    "as_contribution",
    "checked",
    "combine",
    "control_variate",
    "empty_estimate",
    "estimate",
    "estimate_control_variate",
    "estimate_replicates",
    "from_contributions",
    "from_replicates",
    "importance_sampling",
    "mis_weights",
    "multiple_importance_sampling",
    "one_sample_mis",
    "russian_roulette",
    "splitting",
    "stratify",
    "student_t_quantile",
]
