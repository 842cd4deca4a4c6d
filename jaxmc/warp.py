"""Warps: pure maps from uniforms in [0, 1]^k to points of a domain, with their densities.

Mitsuba's grammar: `square_to_X(u, ...)` maps one point of the closed unit square (or interval)
to one sample, `square_to_X_pdf(x, ...)` is its density with respect to the measure named in
the docstring (area, solid angle, Lebesgue), and `X_to_square(x, ...)` inverts the warp. Warps
see one sample at a time; batch them with `jax.vmap`. Directions are unit 3-vectors in the local
frame with +z the normal; `u[0]` drives the polar angle and `u[1]` the azimuth. Results are
finite on the closed box [0, 1]^k and the sample's dtype sets the precision.
"""

from ._warp._frame import coordinate_system as coordinate_system
from ._warp._frame import to_local as to_local
from ._warp._frame import to_world as to_world
from ._warp._microfacet import ggx_distribution as ggx_distribution
from ._warp._microfacet import ggx_smith_g1 as ggx_smith_g1
from ._warp._microfacet import ggx_to_square as ggx_to_square
from ._warp._microfacet import ggx_visible_to_square as ggx_visible_to_square
from ._warp._microfacet import square_to_ggx as square_to_ggx
from ._warp._microfacet import square_to_ggx_pdf as square_to_ggx_pdf
from ._warp._microfacet import square_to_ggx_visible as square_to_ggx_visible
from ._warp._microfacet import square_to_ggx_visible_pdf as square_to_ggx_visible_pdf
from ._warp._planar import box_to_square as box_to_square
from ._warp._planar import parallelogram_to_square as parallelogram_to_square
from ._warp._planar import square_to_box as square_to_box
from ._warp._planar import square_to_box_pdf as square_to_box_pdf
from ._warp._planar import square_to_parallelogram as square_to_parallelogram
from ._warp._planar import square_to_parallelogram_pdf as square_to_parallelogram_pdf
from ._warp._planar import square_to_std_normal as square_to_std_normal
from ._warp._planar import square_to_std_normal_pdf as square_to_std_normal_pdf
from ._warp._planar import square_to_triangle as square_to_triangle
from ._warp._planar import square_to_triangle_pdf as square_to_triangle_pdf
from ._warp._planar import square_to_uniform_disk as square_to_uniform_disk
from ._warp._planar import square_to_uniform_disk_concentric as square_to_uniform_disk_concentric
from ._warp._planar import (
    square_to_uniform_disk_concentric_pdf as square_to_uniform_disk_concentric_pdf,
)
from ._warp._planar import square_to_uniform_disk_pdf as square_to_uniform_disk_pdf
from ._warp._planar import square_to_uniform_triangle as square_to_uniform_triangle
from ._warp._planar import square_to_uniform_triangle_pdf as square_to_uniform_triangle_pdf
from ._warp._planar import std_normal_to_square as std_normal_to_square
from ._warp._planar import triangle_to_square as triangle_to_square
from ._warp._planar import uniform_disk_concentric_to_square as uniform_disk_concentric_to_square
from ._warp._planar import uniform_disk_to_square as uniform_disk_to_square
from ._warp._planar import uniform_triangle_to_square as uniform_triangle_to_square
from ._warp._scalar import exponential_to_interval as exponential_to_interval
from ._warp._scalar import interval_to_exponential as interval_to_exponential
from ._warp._scalar import interval_to_exponential_pdf as interval_to_exponential_pdf
from ._warp._scalar import interval_to_std_normal as interval_to_std_normal
from ._warp._scalar import interval_to_std_normal_pdf as interval_to_std_normal_pdf
from ._warp._scalar import std_normal_to_interval as std_normal_to_interval
from ._warp._spherical import cosine_hemisphere_to_square as cosine_hemisphere_to_square
from ._warp._spherical import power_cosine_hemisphere_to_square as power_cosine_hemisphere_to_square
from ._warp._spherical import square_to_cosine_hemisphere as square_to_cosine_hemisphere
from ._warp._spherical import square_to_cosine_hemisphere_pdf as square_to_cosine_hemisphere_pdf
from ._warp._spherical import square_to_power_cosine_hemisphere as square_to_power_cosine_hemisphere
from ._warp._spherical import (
    square_to_power_cosine_hemisphere_pdf as square_to_power_cosine_hemisphere_pdf,
)
from ._warp._spherical import square_to_uniform_cone as square_to_uniform_cone
from ._warp._rectangle import min_solid_angle as min_solid_angle
from ._warp._rectangle import rectangle_solid_angle as rectangle_solid_angle
from ._warp._rectangle import spherical_rectangle_to_square as spherical_rectangle_to_square
from ._warp._rectangle import square_to_spherical_rectangle as square_to_spherical_rectangle
from ._warp._rectangle import (
    square_to_spherical_rectangle_pdf as square_to_spherical_rectangle_pdf,
)
from ._warp._spherical import square_to_uniform_cone_pdf as square_to_uniform_cone_pdf
from ._warp._spherical import square_to_uniform_hemisphere as square_to_uniform_hemisphere
from ._warp._spherical import square_to_uniform_hemisphere_pdf as square_to_uniform_hemisphere_pdf
from ._warp._spherical import square_to_uniform_sphere as square_to_uniform_sphere
from ._warp._spherical import square_to_uniform_sphere_pdf as square_to_uniform_sphere_pdf
from ._warp._spherical import uniform_cone_to_square as uniform_cone_to_square
from ._warp._spherical import uniform_hemisphere_to_square as uniform_hemisphere_to_square
from ._warp._spherical import uniform_sphere_to_square as uniform_sphere_to_square

__all__ = [
    "box_to_square",
    "coordinate_system",
    "cosine_hemisphere_to_square",
    "exponential_to_interval",
    "ggx_distribution",
    "ggx_smith_g1",
    "ggx_to_square",
    "ggx_visible_to_square",
    "interval_to_exponential",
    "interval_to_exponential_pdf",
    "interval_to_std_normal",
    "interval_to_std_normal_pdf",
    "min_solid_angle",
    "parallelogram_to_square",
    "power_cosine_hemisphere_to_square",
    "rectangle_solid_angle",
    "spherical_rectangle_to_square",
    "square_to_box",
    "square_to_box_pdf",
    "square_to_cosine_hemisphere",
    "square_to_cosine_hemisphere_pdf",
    "square_to_ggx",
    "square_to_ggx_pdf",
    "square_to_ggx_visible",
    "square_to_ggx_visible_pdf",
    "square_to_parallelogram",
    "square_to_parallelogram_pdf",
    "square_to_power_cosine_hemisphere",
    "square_to_power_cosine_hemisphere_pdf",
    "square_to_spherical_rectangle",
    "square_to_spherical_rectangle_pdf",
    "square_to_std_normal",
    "square_to_std_normal_pdf",
    "square_to_triangle",
    "square_to_triangle_pdf",
    "square_to_uniform_cone",
    "square_to_uniform_cone_pdf",
    "square_to_uniform_disk",
    "square_to_uniform_disk_concentric",
    "square_to_uniform_disk_concentric_pdf",
    "square_to_uniform_disk_pdf",
    "square_to_uniform_hemisphere",
    "square_to_uniform_hemisphere_pdf",
    "square_to_uniform_sphere",
    "square_to_uniform_sphere_pdf",
    "square_to_uniform_triangle",
    "square_to_uniform_triangle_pdf",
    "std_normal_to_interval",
    "std_normal_to_square",
    "to_local",
    "to_world",
    "triangle_to_square",
    "uniform_cone_to_square",
    "uniform_disk_concentric_to_square",
    "uniform_disk_to_square",
    "uniform_hemisphere_to_square",
    "uniform_sphere_to_square",
    "uniform_triangle_to_square",
]
