"""Log-log interpolation on an error-versus-time curve."""

from __future__ import annotations

import math
from collections.abc import Sequence


def _between(x: float, x0: float, x1: float, y0: float, y1: float) -> float:
    """y at x on the straight line through (x0, y0), (x1, y1) in log-log coordinates.

    Falls back to linear coordinates where a value is 0 (log undefined).
    """
    if x0 == x1:
        return min(y0, y1)
    if min(x, x0, x1, y0, y1) > 0:
        fraction = (math.log(x) - math.log(x0)) / (math.log(x1) - math.log(x0))
        return math.exp(math.log(y0) + fraction * (math.log(y1) - math.log(y0)))
    return y0 + (x - x0) * (y1 - y0) / (x1 - x0)


def time_to_error(times: Sequence[float], errors: Sequence[float], target: float) -> float | None:
    """Time at which a curve, walked in budget order, first falls to `target` or below.

    The first budget's time if its error is already at or below target; otherwise log-log
    interpolation between the last point above and the first point at or below the target;
    None if no point reaches it.
    """
    for index, (time, error) in enumerate(zip(times, errors, strict=True)):
        if error <= target:
            if index == 0:
                return time
            previous_time, previous_error = times[index - 1], errors[index - 1]
            if not math.isfinite(previous_error):
                return time
            # Interpolate time as a function of error (the inverse of the same straight line).
            return _between(target, previous_error, error, previous_time, time)
    return None


def error_at_time(times: Sequence[float], errors: Sequence[float], seconds: float) -> float | None:
    """Error of a curve at `seconds`: log-log interpolation between the measured points.

    The points are ordered by time (timings of small budgets may be non-monotone). At a measured
    time the smallest error measured at that time; None outside [min time, max time].
    """
    points = sorted(zip(times, errors, strict=True))
    if not points or seconds < points[0][0] or seconds > points[-1][0]:
        return None
    exact = [error for time, error in points if time == seconds]
    if exact:
        return min(exact)
    for (t0, e0), (t1, e1) in zip(points, points[1:]):
        if t0 < seconds < t1:
            return _between(seconds, t0, t1, e0, e1)
    raise AssertionError("unreachable: seconds lies inside the measured range")
