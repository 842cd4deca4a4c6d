"""Tabulated densities: piecewise-constant on equal bins in 1D and on a grid of cells in 2D."""

from typing import ClassVar, final

import jax.numpy as jnp
from jaxtyping import Array, Float

from ._base import (
    AbstractDistribution,
    ArrayOrSequence,
    as_float_array,
    check_uniforms,
    is_concrete,
    safe_divide,
)
from ._weights import sample_reuse_from_weights, validate_weights


def _bin_of(position: Array, low: Array, high: Array, count: int) -> tuple[Array, Array]:
    """Bin index (clamped to 0..count-1) of `position` in [low, high] and whether it is inside."""
    inside = (position >= low) & (position <= high)
    scaled = (position - low) / (high - low) * count
    index = jnp.clip(jnp.floor(scaled), 0, count - 1).astype(jnp.int32)
    return jnp.where(inside, index, jnp.zeros_like(index)), inside


def _check_interval(low: Array, high: Array, name: str) -> Array:
    if is_concrete(low, high):
        if not bool(jnp.all(jnp.isfinite(low) & jnp.isfinite(high) & (low < high))):
            raise ValueError(f"{name}: need finite low < high, got low={low}, high={high}.")
    return low


def _cdf_below(values: Float[Array, " n"], index: Array) -> Float[Array, ""]:
    """Sum of `values[:index]`, i.e. the unnormalised CDF at the lower edge of bin `index`."""
    cdf = jnp.cumsum(values)
    return jnp.where(index > 0, cdf[jnp.maximum(index - 1, 0)], jnp.zeros_like(cdf[0]))


@final
class PiecewiseConstant1D(AbstractDistribution):
    """Density proportional to `values` on `n` equal bins of [low, high] (Lebesgue measure).

    Inverse-CDF sampling: `u[0]` picks the bin through the cumulative sum and is reused,
    rescaled, as the position inside the bin, so the map is monotone and `inverse` is exact.
    Zero-valued bins never produce samples. `pdf`, `integral` and the samples are
    differentiable in `values`, `low` and `high`. Support: [low, high] minus the zero bins; an
    integrand nonzero in a zero bin is silently missed by importance sampling (check with
    `jaxmc.testing.support_coverage`).

    Args:
        values: non-negative, finite, not-all-zero bin heights, shape `(n,)`.
        low: the interval's lower end, a scalar below `high`.
        high: the interval's upper end, a scalar.
    """

    values: Float[Array, " n"]
    low: Float[Array, ""]
    high: Float[Array, ""]
    dimension: ClassVar[int] = 1
    measure: ClassVar[str] = "lebesgue"

    def __init__(
        self, values: ArrayOrSequence, low: ArrayOrSequence = 0.0, high: ArrayOrSequence = 1.0
    ):
        values = as_float_array(values, "PiecewiseConstant1D")
        if values.ndim != 1:
            raise ValueError(f"PiecewiseConstant1D: values must be (n,), got {values.shape}.")
        self.values = validate_weights(values, "PiecewiseConstant1D")
        self.low = as_float_array(low, "PiecewiseConstant1D low", values.dtype)
        self.high = as_float_array(high, "PiecewiseConstant1D high", values.dtype)
        if self.low.shape != () or self.high.shape != ():
            raise ValueError("PiecewiseConstant1D: low and high must be scalars.")
        _check_interval(self.low, self.high, "PiecewiseConstant1D")

    @property
    def integral(self) -> Float[Array, ""]:
        """The normaliser: integral of the unnormalised step function over [low, high]."""
        return jnp.sum(self.values) * (self.high - self.low) / self.values.shape[0]

    def _sample_with_bin(self, u: Array) -> tuple[Array, Array]:
        check_uniforms(u, 1, "PiecewiseConstant1D")
        index, offset = sample_reuse_from_weights(self.values, u[0])
        n = self.values.shape[0]
        position = self.low + (index.astype(offset.dtype) + offset) * (self.high - self.low) / n
        return jnp.clip(position, self.low, self.high), index

    def sample(self, u: Float[Array, " 1"]) -> Float[Array, ""]:
        """A point in [low, high] (shape `()`); `u` has shape `(1,)`."""
        return self._sample_with_bin(u)[0]

    def pdf(self, x: Float[Array, ""]) -> Float[Array, ""]:
        """Density per unit length at `x` (shape `()`); 0 outside [low, high]."""
        index, inside = _bin_of(x, self.low, self.high, self.values.shape[0])
        return jnp.where(inside, safe_divide(self.values[index], self.integral), 0.0)

    def sample_and_pdf(self, u: Float[Array, " 1"]) -> tuple[Float[Array, ""], Float[Array, ""]]:
        """Sample and its density, read from the chosen bin (robust to rounding at bin edges)."""
        position, index = self._sample_with_bin(u)
        return position, safe_divide(self.values[index], self.integral)

    def inverse(self, x: Float[Array, ""]) -> Float[Array, " 1"]:
        """The uniform `(1,)` that `sample` maps to `x`: the normalised CDF at `x`."""
        n = self.values.shape[0]
        index, _ = _bin_of(x, self.low, self.high, n)
        offset = (x - self.low) / (self.high - self.low) * n - index.astype(x.dtype)
        offset = jnp.clip(offset, 0.0, 1.0)
        cdf = _cdf_below(self.values, index) + offset * self.values[index]
        return jnp.clip(cdf / jnp.sum(self.values), 0.0, 1.0)[None]


@final
class PiecewiseConstant2D(AbstractDistribution):
    """Density proportional to `values[i, j]` on an (H, W) grid of cells over a box (area measure).

    Environment-map style: a marginal distribution over the H rows (row sums) and, per row, a
    conditional distribution over its W cells. Coordinate `k` of a point runs along axis `k`
    of `values`: `x[0]` in [low[0], high[0]] is the row direction (H bins), `x[1]` in
    [low[1], high[1]] the column direction (W bins). `u[0]` drives the marginal (the row and
    `x[0]`, the most important decision, where QMC points are best), `u[1]` the conditional
    (the column and `x[1]`). Zero-valued cells never produce samples.

    Args:
        values: non-negative, finite, not-all-zero cell heights, shape `(H, W)`.
        box: `(low, high)` with `low`, `high` of shape `(2,)`; defaults to the unit square.
    """

    values: Float[Array, "rows columns"]
    low: Float[Array, " 2"]
    high: Float[Array, " 2"]
    dimension: ClassVar[int] = 2
    measure: ClassVar[str] = "area"

    def __init__(
        self,
        values: ArrayOrSequence,
        box: tuple[ArrayOrSequence, ArrayOrSequence] = ((0, 0), (1, 1)),
    ):
        values = as_float_array(values, "PiecewiseConstant2D")
        if values.ndim != 2:
            raise ValueError(f"PiecewiseConstant2D: values must be (H, W), got {values.shape}.")
        self.values = validate_weights(values, "PiecewiseConstant2D")
        if len(box) != 2:
            raise ValueError("PiecewiseConstant2D: box must be (low, high).")
        self.low = as_float_array(box[0], "PiecewiseConstant2D low", values.dtype)
        self.high = as_float_array(box[1], "PiecewiseConstant2D high", values.dtype)
        if self.low.shape != (2,) or self.high.shape != (2,):
            raise ValueError("PiecewiseConstant2D: box corners must have shape (2,).")
        _check_interval(self.low, self.high, "PiecewiseConstant2D")

    @property
    def integral(self) -> Float[Array, ""]:
        """The normaliser: integral of the unnormalised step function over the box."""
        rows, columns = self.values.shape
        return jnp.sum(self.values) * jnp.prod(self.high - self.low) / (rows * columns)

    def _sample_with_cell(self, u: Array) -> tuple[Array, Array, Array]:
        check_uniforms(u, 2, "PiecewiseConstant2D")
        rows, columns = self.values.shape
        row, row_offset = sample_reuse_from_weights(jnp.sum(self.values, axis=1), u[0])
        column, column_offset = sample_reuse_from_weights(self.values[row], u[1])
        cell = jnp.stack([row, column]).astype(row_offset.dtype)
        offset = jnp.stack([row_offset, column_offset])
        counts = jnp.asarray([rows, columns], row_offset.dtype)
        position = self.low + (cell + offset) * (self.high - self.low) / counts
        return jnp.clip(position, self.low, self.high), row, column

    def sample(self, u: Float[Array, " 2"]) -> Float[Array, " 2"]:
        """A point `(2,)` in the box; `u[0]` sets the row coordinate, `u[1]` the column one."""
        return self._sample_with_cell(u)[0]

    def pdf(self, x: Float[Array, " 2"]) -> Float[Array, ""]:
        """Density per unit area at `x` (shape `(2,)`); 0 outside the box."""
        rows, columns = self.values.shape
        row, row_inside = _bin_of(x[0], self.low[0], self.high[0], rows)
        column, column_inside = _bin_of(x[1], self.low[1], self.high[1], columns)
        density = safe_divide(self.values[row, column], self.integral)
        return jnp.where(row_inside & column_inside, density, 0.0)

    def sample_and_pdf(self, u: Float[Array, " 2"]) -> tuple[Float[Array, " 2"], Float[Array, ""]]:
        """Sample and its density, read from the chosen cell (robust to rounding at edges)."""
        position, row, column = self._sample_with_cell(u)
        return position, safe_divide(self.values[row, column], self.integral)

    def inverse(self, x: Float[Array, " 2"]) -> Float[Array, " 2"]:
        """The uniforms `(2,)` that `sample` maps to `x`: (marginal CDF, conditional CDF)."""
        rows, columns = self.values.shape
        row_sums = jnp.sum(self.values, axis=1)
        row, _ = _bin_of(x[0], self.low[0], self.high[0], rows)
        column, _ = _bin_of(x[1], self.low[1], self.high[1], columns)
        unit = (x - self.low) / (self.high - self.low)
        row_offset = jnp.clip(unit[0] * rows - row.astype(x.dtype), 0.0, 1.0)
        column_offset = jnp.clip(unit[1] * columns - column.astype(x.dtype), 0.0, 1.0)
        marginal = (_cdf_below(row_sums, row) + row_offset * row_sums[row]) / jnp.sum(row_sums)
        conditional = safe_divide(
            _cdf_below(self.values[row], column) + column_offset * self.values[row, column],
            row_sums[row],
        )
        return jnp.clip(jnp.stack([marginal, conditional]), 0.0, 1.0)
