"""Uniform distributions on boxes, disks, triangles, parallelograms, spheres and cones.

Each is a tiny Module that calls the matching warp in `jaxmc.warp`, so estimators accept one
type for fitted and fixed samplers alike.
"""

from typing import ClassVar, final

import jax.numpy as jnp
from jaxtyping import Array, Float

from .. import warp
from ._base import (
    AbstractDistribution,
    ArrayOrSequence,
    as_float_array,
    check_uniforms,
    is_concrete,
)


def _point(value: ArrayOrSequence, name: str, dtype=None) -> Float[Array, " d"]:
    array = as_float_array(value, name, dtype)
    if array.ndim != 1:
        raise ValueError(f"{name} must be a vector of shape (d,), got shape {array.shape}.")
    return array


def _vertices(name: str, *points: ArrayOrSequence) -> tuple[Array, ...]:
    first = _point(points[0], name)
    arrays = (first,) + tuple(_point(point, name, first.dtype) for point in points[1:])
    if len({array.shape for array in arrays}) != 1 or first.shape[0] not in (2, 3):
        raise ValueError(f"{name}: points must all have shape (2,) or all (3,).")
    return arrays


@final
class UniformBox(AbstractDistribution):
    """Uniform on the axis-aligned box [low, high] in R^d (Lebesgue measure).

    `u[i]` drives coordinate `i` linearly; `dimension` is d. Support: the box only; as an
    importance-sampling proposal it must cover the integrand's support (check with
    `jaxmc.testing.support_coverage`).

    Args:
        low: lower corner, shape `(d,)`, below `high` componentwise.
        high: upper corner, shape `(d,)`.
    """

    low: Float[Array, " d"]
    high: Float[Array, " d"]
    measure: ClassVar[str] = "lebesgue"

    def __init__(self, low: ArrayOrSequence, high: ArrayOrSequence):
        self.low = _point(low, "UniformBox low")
        self.high = _point(high, "UniformBox high", self.low.dtype)
        if self.low.shape != self.high.shape:
            raise ValueError("UniformBox: low and high must have the same shape.")
        if is_concrete(self.low, self.high) and not bool(jnp.all(self.low < self.high)):
            raise ValueError("UniformBox: need low < high in every coordinate.")

    @property
    def dimension(self) -> int:
        """Uniforms per sample: the dimension d of the box (static)."""
        return self.low.shape[0]

    def sample(self, u: Float[Array, " d"]) -> Float[Array, " d"]:
        """A point `(d,)` of the box."""
        check_uniforms(u, self.dimension, "UniformBox")
        return warp.square_to_box(u, self.low, self.high)

    def pdf(self, x: Float[Array, " d"]) -> Float[Array, ""]:
        """1 / volume inside the closed box, 0 outside (Lebesgue measure)."""
        return warp.square_to_box_pdf(x, self.low, self.high)

    def inverse(self, x: Float[Array, " d"]) -> Float[Array, " d"]:
        """The uniforms `(d,)` that map to `x`."""
        return warp.box_to_square(x, self.low, self.high)


@final
class UniformDisk(AbstractDistribution):
    """Uniform on the unit disk by Shirley's concentric map (area measure, density 1/pi).

    The concentric map keeps neighbouring uniforms together, which QMC points reward.
    """

    dimension: ClassVar[int] = 2
    measure: ClassVar[str] = "area"

    def sample(self, u: Float[Array, " 2"]) -> Float[Array, " 2"]:
        """A point `(2,)` of the unit disk."""
        check_uniforms(u, 2, "UniformDisk")
        return warp.square_to_uniform_disk_concentric(u)

    def pdf(self, x: Float[Array, " 2"]) -> Float[Array, ""]:
        """1 / pi on the closed unit disk, 0 outside (area measure)."""
        return warp.square_to_uniform_disk_concentric_pdf(x)

    def inverse(self, x: Float[Array, " 2"]) -> Float[Array, " 2"]:
        """The uniforms `(2,)` that map to `x`."""
        return warp.uniform_disk_concentric_to_square(x)


@final
class UniformTriangle(AbstractDistribution):
    """Uniform on the triangle (p0, p1, p2) in 2-D or 3-D (area measure, density 1/area).

    `u[0]` sets the distance from p0, `u[1]` the split between p1 and p2.

    Args:
        p0: first vertex, shape `(2,)` or `(3,)`.
        p1: second vertex, the same shape as `p0`.
        p2: third vertex, the same shape as `p0`.
    """

    p0: Float[Array, " d"]
    p1: Float[Array, " d"]
    p2: Float[Array, " d"]
    dimension: ClassVar[int] = 2
    measure: ClassVar[str] = "area"

    def __init__(self, p0: ArrayOrSequence, p1: ArrayOrSequence, p2: ArrayOrSequence):
        self.p0, self.p1, self.p2 = _vertices("UniformTriangle", p0, p1, p2)

    def sample(self, u: Float[Array, " 2"]) -> Float[Array, " d"]:
        """A point `(d,)` of the triangle."""
        check_uniforms(u, 2, "UniformTriangle")
        return warp.square_to_triangle(u, self.p0, self.p1, self.p2)

    def pdf(self, x: Float[Array, " d"]) -> Float[Array, ""]:
        """1 / area on the triangle, 0 off it (area measure)."""
        return warp.square_to_triangle_pdf(x, self.p0, self.p1, self.p2)

    def inverse(self, x: Float[Array, " d"]) -> Float[Array, " 2"]:
        """The uniforms `(2,)` that map to a point `x` of the triangle."""
        return warp.triangle_to_square(x, self.p0, self.p1, self.p2)


@final
class UniformParallelogram(AbstractDistribution):
    """Uniform on origin + s edge0 + t edge1, (s, t) in [0, 1]^2, in 2-D or 3-D (area measure).

    `u[0]` drives `s` (along `edge0`), `u[1]` drives `t` (along `edge1`).

    Args:
        origin: the corner, shape `(2,)` or `(3,)`.
        edge0: the first edge vector (driven by `u[0]`), the same shape as `origin`.
        edge1: the second edge vector (driven by `u[1]`), the same shape as `origin`.
    """

    origin: Float[Array, " d"]
    edge0: Float[Array, " d"]
    edge1: Float[Array, " d"]
    dimension: ClassVar[int] = 2
    measure: ClassVar[str] = "area"

    def __init__(self, origin: ArrayOrSequence, edge0: ArrayOrSequence, edge1: ArrayOrSequence):
        self.origin, self.edge0, self.edge1 = _vertices(
            "UniformParallelogram", origin, edge0, edge1
        )

    def sample(self, u: Float[Array, " 2"]) -> Float[Array, " d"]:
        """A point `(d,)` of the parallelogram."""
        check_uniforms(u, 2, "UniformParallelogram")
        return warp.square_to_parallelogram(u, self.origin, self.edge0, self.edge1)

    def pdf(self, x: Float[Array, " d"]) -> Float[Array, ""]:
        """1 / |edge0 x edge1| on the parallelogram, 0 off it (area measure)."""
        return warp.square_to_parallelogram_pdf(x, self.origin, self.edge0, self.edge1)

    def inverse(self, x: Float[Array, " d"]) -> Float[Array, " 2"]:
        """The uniforms `(2,)` that map to a point `x` of the parallelogram."""
        return warp.parallelogram_to_square(x, self.origin, self.edge0, self.edge1)


@final
class UniformSphere(AbstractDistribution):
    """Uniform direction on the unit sphere (solid angle measure, density 1 / (4 pi)).

    `u[0]` sets the polar angle (z), `u[1]` the azimuth.
    """

    dimension: ClassVar[int] = 2
    measure: ClassVar[str] = "solid_angle"

    def sample(self, u: Float[Array, " 2"]) -> Float[Array, " 3"]:
        """A unit vector `(3,)`."""
        check_uniforms(u, 2, "UniformSphere")
        return warp.square_to_uniform_sphere(u)

    def pdf(self, x: Float[Array, " 3"]) -> Float[Array, ""]:
        """1 / (4 pi) per unit solid angle."""
        return warp.square_to_uniform_sphere_pdf(x)

    def inverse(self, x: Float[Array, " 3"]) -> Float[Array, " 2"]:
        """The uniforms `(2,)` that map to direction `x`."""
        return warp.uniform_sphere_to_square(x)


@final
class UniformHemisphere(AbstractDistribution):
    """Uniform direction on the hemisphere z >= 0 (solid angle measure, density 1 / (2 pi)).

    `u[0]` sets the polar angle, `u[1]` the azimuth.
    """

    dimension: ClassVar[int] = 2
    measure: ClassVar[str] = "solid_angle"

    def sample(self, u: Float[Array, " 2"]) -> Float[Array, " 3"]:
        """A unit vector `(3,)` with z >= 0."""
        check_uniforms(u, 2, "UniformHemisphere")
        return warp.square_to_uniform_hemisphere(u)

    def pdf(self, x: Float[Array, " 3"]) -> Float[Array, ""]:
        """1 / (2 pi) per unit solid angle on the upper hemisphere, 0 below."""
        return warp.square_to_uniform_hemisphere_pdf(x)

    def inverse(self, x: Float[Array, " 3"]) -> Float[Array, " 2"]:
        """The uniforms `(2,)` that map to direction `x`."""
        return warp.uniform_hemisphere_to_square(x)


@final
class CosineHemisphere(AbstractDistribution):
    """Cosine-weighted direction about +z (solid angle measure, density cos(theta) / pi).

    `u[0]` sets the polar angle, `u[1]` the azimuth. Support: the upper hemisphere only (pdf 0
    for z <= 0), so it cannot estimate a whole-sphere integrand (check with
    `jaxmc.testing.support_coverage(f, CosineHemisphere(), "sphere")`).
    """

    dimension: ClassVar[int] = 2
    measure: ClassVar[str] = "solid_angle"

    def sample(self, u: Float[Array, " 2"]) -> Float[Array, " 3"]:
        """A unit vector `(3,)` with z >= 0."""
        check_uniforms(u, 2, "CosineHemisphere")
        return warp.square_to_cosine_hemisphere(u)

    def pdf(self, x: Float[Array, " 3"]) -> Float[Array, ""]:
        """cos(theta) / pi per unit solid angle on the upper hemisphere, 0 below."""
        return warp.square_to_cosine_hemisphere_pdf(x)

    def inverse(self, x: Float[Array, " 3"]) -> Float[Array, " 2"]:
        """The uniforms `(2,)` that map to direction `x`."""
        return warp.cosine_hemisphere_to_square(x)


@final
class UniformCone(AbstractDistribution):
    """Uniform direction in the cone of half-angle theta_max about +z (solid angle measure).

    Stored as `one_minus_cos_cutoff = 1 - cos(theta_max)`, the stable form for small cones
    (`cos_cutoff` itself rounds to 1 in float32 below theta_max of about 3e-4). `u[0]` sets
    1 - cos(theta) = u[0] (1 - cos theta_max) (0 is the axis), `u[1]` the azimuth.

    Args:
        cos_cutoff: cos(theta_max) in [-1, 1), or
        one_minus_cos_cutoff: (keyword) 1 - cos(theta_max) in (0, 2], which takes precedence.
    """

    one_minus_cos_cutoff: Float[Array, ""]
    dimension: ClassVar[int] = 2
    measure: ClassVar[str] = "solid_angle"

    def __init__(
        self,
        cos_cutoff: ArrayOrSequence | None = None,
        *,
        one_minus_cos_cutoff: ArrayOrSequence | None = None,
    ):
        if one_minus_cos_cutoff is None:
            if cos_cutoff is None:
                raise ValueError("UniformCone: give cos_cutoff or one_minus_cos_cutoff.")
            one_minus_cos_cutoff = 1.0 - as_float_array(cos_cutoff, "UniformCone")
        extent = as_float_array(one_minus_cos_cutoff, "UniformCone")
        if extent.shape != ():
            raise ValueError("UniformCone: the cutoff must be a scalar.")
        if is_concrete(extent) and not bool((extent > 0) & (extent <= 2)):
            raise ValueError(f"UniformCone: need 0 < 1 - cos_cutoff <= 2, got {extent}.")
        self.one_minus_cos_cutoff = extent

    @classmethod
    def subtending_sphere(cls, radius: ArrayOrSequence, distance: ArrayOrSequence) -> "UniformCone":
        """The cone subtended by a sphere of `radius` seen from `distance` > radius (stable)."""
        sin_squared = (as_float_array(radius, "radius") / as_float_array(distance, "distance")) ** 2
        return cls(one_minus_cos_cutoff=sin_squared / (1.0 + jnp.sqrt(1.0 - sin_squared)))

    @property
    def solid_angle(self) -> Float[Array, ""]:
        """The cone's solid angle, 2 pi (1 - cos theta_max)."""
        return 2.0 * jnp.pi * self.one_minus_cos_cutoff

    def sample(self, u: Float[Array, " 2"]) -> Float[Array, " 3"]:
        """A unit vector `(3,)` in the cone."""
        check_uniforms(u, 2, "UniformCone")
        return warp.square_to_uniform_cone(u, one_minus_cos_cutoff=self.one_minus_cos_cutoff)

    def pdf(self, x: Float[Array, " 3"]) -> Float[Array, ""]:
        """1 / (2 pi (1 - cos theta_max)) inside the cone, 0 outside (solid angle measure)."""
        return warp.square_to_uniform_cone_pdf(x, one_minus_cos_cutoff=self.one_minus_cos_cutoff)

    def inverse(self, x: Float[Array, " 3"]) -> Float[Array, " 2"]:
        """The uniforms `(2,)` that map to direction `x`."""
        return warp.uniform_cone_to_square(x, one_minus_cos_cutoff=self.one_minus_cos_cutoff)
