"""Products of independent distributions: x = (x_1, ..., x_k) with density prod_i p_i(x_i)."""

from typing import final

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._base import AbstractDistribution, check_uniforms

# Products of measures that are again one of the named measures. A product of densities with
# respect to other measures (area x solid angle, ...) has no name here, so it is refused rather
# than mislabelled.
_PRODUCT_MEASURES = {
    frozenset({"lebesgue"}): "lebesgue",
    frozenset({"counting"}): "counting",
}


@final
class Product(AbstractDistribution):
    """Independent coordinates: the joint density is the product of the components' densities.

    A sample concatenates the components' samples (each flattened to 1-D: a scalar sample gives
    one coordinate, a `(k,)` sample k); component i reads the next `components[i].dimension`
    uniforms of `u`, in order. The pdf is `prod_i p_i(x_i)` with respect to the product measure,
    which for Lebesgue components is Lebesgue measure on the concatenated space. This is the
    separable (VEGAS-like) importance density: e.g. one `PiecewiseConstant1D` per coordinate of
    the unit cube.

    The pdf is the plain product of the factors, so a NaN or negative factor (a broken
    component) shows in the result rather than being hidden; it is 0 where any factor is 0.

    Args:
        components: a non-empty sequence of `AbstractDistribution`s, all with Lebesgue measure
            (or all counting); each `sample` must return shape `()` or `(k,)`.
    """

    components: tuple[AbstractDistribution, ...]

    def __init__(self, components):
        components = tuple(components)
        if not components:
            raise ValueError("Product needs at least one component.")
        for component in components:
            if not isinstance(component, AbstractDistribution):
                raise ValueError(f"Product components must be distributions, got {component!r}.")
        measures = frozenset(component.measure for component in components)
        if measures not in _PRODUCT_MEASURES:
            raise ValueError(
                "Product components must all have Lebesgue (or all counting) measure, got "
                f"{sorted(measures)}."
            )
        dtype = jnp.zeros(()).dtype
        for component in components:
            shape = jax.eval_shape(component.sample, jnp.zeros((component.dimension,), dtype))
            if len(shape.shape) > 1:
                raise ValueError(
                    f"Product components must give scalar or 1-D samples, got {shape.shape}."
                )
        self.components = components

    @property
    def dimension(self) -> int:
        """Uniforms per sample: the sum of the components' dimensions (static)."""
        return sum(component.dimension for component in self.components)

    @property
    def measure(self) -> str:
        """The product of the components' (shared) measure."""
        return _PRODUCT_MEASURES[frozenset(c.measure for c in self.components)]

    @property
    def _sizes(self) -> tuple[int, ...]:
        dtype = jnp.zeros(()).dtype
        return tuple(
            max(1, int(jax.eval_shape(c.sample, jnp.zeros((c.dimension,), dtype)).size))
            for c in self.components
        )

    def _split(self, values: Array, sizes: tuple[int, ...]) -> list[Array]:
        parts, offset = [], 0
        for size in sizes:
            parts.append(values[offset : offset + size])
            offset += size
        return parts

    def _restore(self, component: AbstractDistribution, part: Array) -> Array:
        # A component with scalar samples gets its scalar back.
        shape = jax.eval_shape(component.sample, jnp.zeros((component.dimension,), part.dtype))
        return part.reshape(shape.shape)

    def sample(self, u: Float[Array, " dimension"]) -> Float[Array, " size"]:
        """The concatenated sample, shape `(sum of component sample sizes,)`."""
        check_uniforms(u, self.dimension, "Product")
        uniforms = self._split(u, tuple(c.dimension for c in self.components))
        return jnp.concatenate(
            [
                jnp.reshape(component.sample(part), (-1,))
                for component, part in zip(self.components, uniforms, strict=True)
            ]
        )

    def pdf(self, x: Float[Array, " size"]) -> Float[Array, ""]:
        """prod_i p_i(x_i) at a concatenated point `x`; 0 if any factor is 0."""
        sizes = self._sizes
        if jnp.shape(x) != (sum(sizes),):
            raise ValueError(f"Product.pdf expects shape ({sum(sizes)},), got {jnp.shape(x)}.")
        densities = jnp.stack(
            [
                component.pdf(self._restore(component, part))
                for component, part in zip(self.components, self._split(x, sizes), strict=True)
            ]
        )
        return jnp.prod(densities)

    def sample_and_pdf(
        self, u: Float[Array, " dimension"]
    ) -> tuple[Float[Array, " size"], Float[Array, ""]]:
        """The sample and its density, each component's pair from its own `sample_and_pdf`."""
        check_uniforms(u, self.dimension, "Product")
        uniforms = self._split(u, tuple(c.dimension for c in self.components))
        pairs = [
            component.sample_and_pdf(part)
            for component, part in zip(self.components, uniforms, strict=True)
        ]
        sample = jnp.concatenate([jnp.reshape(value, (-1,)) for value, _ in pairs])
        return sample, jnp.prod(jnp.stack([density for _, density in pairs]))

    def inverse(self, x: Float[Array, " size"]) -> Float[Array, " dimension"]:
        """The uniforms `(dimension,)` that `sample` maps to `x`, if every component inverts."""
        missing = [type(c).__name__ for c in self.components if not hasattr(c, "inverse")]
        if missing:
            raise AttributeError(f"Product.inverse: components without inverse: {missing}.")
        parts = self._split(x, self._sizes)
        return jnp.concatenate(
            [
                jnp.reshape(component.inverse(self._restore(component, part)), (-1,))
                for component, part in zip(self.components, parts, strict=True)
            ]
        )
