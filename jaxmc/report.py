"""Error against sample count and against wall time for named estimators of one integral.

- `convergence(estimators, reference, budgets, key=...)`: run each named estimator
  `estimator(key, budget)` over budgets and independent replicates, time every run with
  `block_until_ready` (compile time kept apart), and return a `ConvergenceReport` of `Record`s:
  RMSE, bias with its standard error, coverage of the reported 95% intervals, variance per
  sample and efficiency 1/(σ²·t).
- `ConvergenceReport`: `table()` (text / Markdown), `to_csv`, `to_json` / `from_json`,
  `plot()` (two log-log panels), `time_to_error`, `error_at_time`.
- `integrate_estimator(integrand, **kwargs)`: `jaxmc.integrate` as a jitted estimator.
- `Outcome` and `seed_from_key`: for peer estimators written with numpy or other libraries.
- `genz_study(dimension, key=...)`: jaxmc's estimators on the six Genz families (the study
  behind `python -m jaxmc report genz`), returning a `GenzStudy` (summary table, plots, `save`).

See `docs/report.md`.
"""

from ._report._convergence_report import ConvergenceReport as ConvergenceReport
from ._report._genz import GENZ_METHODS as GENZ_METHODS
from ._report._genz import SEPARABLE_FAMILIES as SEPARABLE_FAMILIES
from ._report._genz import GenzStudy as GenzStudy
from ._report._genz import genz_estimators as genz_estimators
from ._report._genz import genz_study as genz_study
from ._report._genz import separable_importance_density as separable_importance_density
from ._report._records import Record as Record
from ._report._results import Outcome as Outcome
from ._report._study import convergence as convergence
from ._report._study import integrate_estimator as integrate_estimator
from ._report._timing import seed_from_key as seed_from_key

__all__ = [
    "GENZ_METHODS",
    "SEPARABLE_FAMILIES",
    "ConvergenceReport",
    "GenzStudy",
    "Outcome",
    "Record",
    "convergence",
    "genz_estimators",
    "genz_study",
    "integrate_estimator",
    "seed_from_key",
    "separable_importance_density",
]
