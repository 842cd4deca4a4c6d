"""The mean of a rendered image over its pixels, with its standard error, as one `Estimate`."""

import jax.numpy as jnp

from .._estimators._estimate import Estimate


def image_mean(image: Estimate) -> Estimate:
    """Mean over the pixels of a per-pixel `Estimate`, with its standard error, per channel.

    The image's pixels are independent estimates (each pixel has its own samples), so for `P`
    pixels with means `m_i` and standard errors `s_i` the image mean is `sum(m_i) / P` with
    standard error `sqrt(sum(s_i^2)) / P`. This is the error of the image's average radiance,
    e.g. for comparing a render's mean with a reference or with another renderer.

    The result's `count` is the total number of contributions over the pixels (so its
    `confidence_interval` uses the normal quantile for any useful image) and its
    `standard_deviation` is `standard_error * sqrt(count)`, so that `standard_error` is the one
    above; `num_samples` and `num_invalid` add up over the pixels. For a region of the image,
    slice first: `image_mean(jax.tree.map(lambda x: x[rows, columns], image))`. Traceable (it
    works under `jit` and `grad`).

    Args:
        image: per-pixel estimate as `render_path` / `render_direct` return it: `mean` and
            `standard_deviation` of shape `(height, width, *channels)`, `count`, `num_samples`,
            `num_invalid` of shape `(height, width, 1)` (or anything broadcasting against the
            mean's pixel axes). Every pixel needs `count >= 1`.

    Returns:
        `Estimate` with `mean`, `standard_deviation` of shape `(*channels)` (`(3,)` for RGB) and
        scalar `count`, `num_samples`, `num_invalid`.
    """
    if not isinstance(image, Estimate):
        raise TypeError(f"image_mean takes an Estimate, got {type(image).__name__}.")
    mean = jnp.asarray(image.mean)
    if mean.ndim < 2:
        raise ValueError(
            f"image_mean needs a per-pixel Estimate with (height, width, ...) fields, got a mean "
            f"of shape {mean.shape}."
        )
    pixel_axes = (0, 1)
    num_pixels = mean.shape[0] * mean.shape[1]
    error = jnp.broadcast_to(image.standard_error, mean.shape)
    # sqrt(sum s_i^2) relative to the largest s_i: squares of float32 errors above ~1e19 would
    # overflow (and below ~1e-19 underflow), their ratios to the largest do not.
    largest = jnp.max(error, axis=pixel_axes, keepdims=True)
    safe = jnp.where(largest > 0, largest, 1.0)
    root_sum = largest[0, 0] * jnp.sqrt(jnp.sum((error / safe) ** 2, axis=pixel_axes))
    standard_error = root_sum / num_pixels

    def total(field):
        # Sum each pixel's value once: a (height, width, 1) or (height, width) field, or one
        # broadcast from a scalar.
        field = jnp.asarray(field)
        pixels = jnp.broadcast_to(field, mean.shape[:2] + field.shape[2:])
        per_pixel = pixels.reshape(num_pixels, -1)[:, 0]
        return jnp.sum(per_pixel).astype(mean.dtype)

    count = total(image.count)
    return Estimate(
        mean=jnp.mean(mean, axis=pixel_axes),
        standard_deviation=standard_error * jnp.sqrt(count),
        count=count,
        num_samples=total(image.num_samples),
        num_invalid=total(image.num_invalid),
    )
