"""Distributions: `eqx.Module` samplers driven by uniforms from the primary sample space.

Every distribution has `dimension` (uniforms per sample), `measure` (what `pdf` is a density
with respect to: "lebesgue", "area", "solid_angle" or "counting"), `sample(u)`, `pdf(x)` and
`sample_and_pdf(u)`; many also have `inverse(x)`. One sample in, one out: batch with
`jax.vmap`. Parametric distributions hold their parameters as fields, so `jax.grad` and
`optimistix.minimise` act on the distribution itself.
"""

from ._distributions._base import AbstractDistribution as AbstractDistribution
from ._distributions._discrete import AliasTable as AliasTable
from ._distributions._discrete import Discrete as Discrete
from ._distributions._inverse_cdf import InverseCDF as InverseCDF
from ._distributions._lobes import GGX as GGX
from ._distributions._lobes import GGXVisibleNormals as GGXVisibleNormals
from ._distributions._lobes import PowerCosineLobe as PowerCosineLobe
from ._distributions._mixture import Mixture as Mixture
from ._distributions._piecewise import PiecewiseConstant1D as PiecewiseConstant1D
from ._distributions._piecewise import PiecewiseConstant2D as PiecewiseConstant2D
from ._distributions._product import Product as Product
from ._distributions._shapes import CosineHemisphere as CosineHemisphere
from ._distributions._shapes import UniformBox as UniformBox
from ._distributions._shapes import UniformCone as UniformCone
from ._distributions._shapes import UniformDisk as UniformDisk
from ._distributions._shapes import UniformHemisphere as UniformHemisphere
from ._distributions._shapes import UniformParallelogram as UniformParallelogram
from ._distributions._shapes import UniformSphere as UniformSphere
from ._distributions._shapes import UniformTriangle as UniformTriangle
from ._distributions._univariate import Exponential as Exponential
from ._distributions._univariate import Normal as Normal

__all__ = [
    "GGX",
    "AbstractDistribution",
    "AliasTable",
    "CosineHemisphere",
    "Discrete",
    "Exponential",
    "GGXVisibleNormals",
    "InverseCDF",
    "Mixture",
    "Normal",
    "PiecewiseConstant1D",
    "PiecewiseConstant2D",
    "PowerCosineLobe",
    "Product",
    "UniformBox",
    "UniformCone",
    "UniformDisk",
    "UniformHemisphere",
    "UniformParallelogram",
    "UniformSphere",
    "UniformTriangle",
]
