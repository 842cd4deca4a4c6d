"""Perspective pinhole camera with Mitsuba's conventions and a box pixel filter."""

import math

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from ._geometry import ArrayOrSequence

FOV_AXES = ("x", "y", "diagonal", "smaller", "larger")


class Camera(eqx.Module):
    """Perspective pinhole camera (Mitsuba's `perspective` sensor).

    In its local frame the camera sits at the origin and looks along +z with +y up; local +x
    maps to the image's LEFT edge (Mitsuba's convention, so a `to_world` built by Mitsuba's
    `look_at` gives the same picture). Row 0 of the image is the top.

    Attributes:
        to_world: camera-to-world affine transform, shape `(4, 4)`.
        fov_degrees: full field of view in degrees across `fov_axis`, shape `()`.
        width: image width in pixels (static int).
        height: image height in pixels (static int).
        fov_axis: which extent `fov_degrees` spans: `"x"` (width), `"y"` (height),
            `"diagonal"`, `"smaller"` (Mitsuba's default) or `"larger"` (static).
    """

    to_world: Float[Array, "4 4"]
    fov_degrees: Float[Array, ""]
    width: int = eqx.field(static=True)
    height: int = eqx.field(static=True)
    fov_axis: str = eqx.field(static=True)

    def __init__(
        self,
        to_world: ArrayOrSequence,
        fov_degrees: float | int | ArrayLike,
        width: int,
        height: int,
        fov_axis: str = "smaller",
        *,
        dtype=None,
    ):
        dtype = jnp.zeros((), dtype).dtype
        matrix = jnp.asarray(to_world, dtype)
        if matrix.shape != (4, 4):
            raise ValueError(f"to_world must have shape (4, 4), got {matrix.shape}.")
        if int(width) != width or int(height) != height or width < 1 or height < 1:
            raise ValueError(f"width and height must be positive ints, got {width}, {height}.")
        if fov_axis not in FOV_AXES:
            raise ValueError(f"fov_axis must be one of {FOV_AXES}, got {fov_axis!r}.")
        fov = jnp.asarray(fov_degrees, dtype)
        if fov.shape != ():
            raise ValueError(f"fov_degrees must be a scalar, got shape {fov.shape}.")
        if isinstance(fov_degrees, int | float) and not 0.0 < fov_degrees < 180.0:
            raise ValueError(f"fov_degrees must lie in (0, 180), got {fov_degrees}.")
        self.to_world = matrix
        self.fov_degrees = fov
        self.width = int(width)
        self.height = int(height)
        self.fov_axis = fov_axis

    @property
    def num_pixels(self) -> int:
        """`width * height` (static)."""
        return self.width * self.height

    def tangents(self) -> tuple[Float[Array, ""], Float[Array, ""]]:
        """Half-extents `(tan_x, tan_y)` of the image plane at unit distance, shapes `()`."""
        aspect = self.width / self.height
        half = jnp.tan(jnp.deg2rad(self.fov_degrees) / 2.0)
        axis = self.fov_axis
        if axis == "smaller":
            axis = "x" if self.width <= self.height else "y"
        elif axis == "larger":
            axis = "x" if self.width >= self.height else "y"
        if axis == "x":
            return half, half / aspect
        if axis == "y":
            return half * aspect, half
        # diagonal: the half-diagonal of the image plane is `half`.
        scale = half / math.hypot(aspect, 1.0)
        return scale * aspect, scale


def camera_ray(
    camera: Camera, pixel: Int[ArrayLike, "2"], u: Float[ArrayLike, "2"] | ArrayOrSequence
) -> tuple[Float[Array, "3"], Float[Array, "3"]]:
    """Primary ray through the film point `pixel + u` (box filter: `u` uniform over the pixel).

    Uniform `u` in [0, 1)^2 gives film points uniform in area over the pixel's square, so the
    mean of a function of the ray over `u` is the pixel's area average.

    Args:
        camera: the `Camera`.
        pixel: `(column, row)` integer pixel coordinates, shape `(2,)`; column 0 is the left
            edge, row 0 the top.
        u: position inside the pixel, shape `(2,)`; `u[0]` runs left to right, `u[1]` top to
            bottom.

    Returns:
        `(origin, direction)`, shapes `(3,)` each; the direction has unit length.
    """
    dtype = camera.to_world.dtype
    pixel = jnp.asarray(pixel)
    u = jnp.asarray(u, dtype)
    if pixel.shape != (2,) or u.shape != (2,):
        raise ValueError(f"pixel and u must have shape (2,), got {pixel.shape} and {u.shape}.")
    tan_x, tan_y = camera.tangents()
    x = (pixel[0].astype(dtype) + u[0]) / camera.width
    y = (pixel[1].astype(dtype) + u[1]) / camera.height
    local = jnp.stack([(1.0 - 2.0 * x) * tan_x, (1.0 - 2.0 * y) * tan_y, jnp.ones((), dtype)])
    direction = camera.to_world[:3, :3] @ local
    return camera.to_world[:3, 3], direction / jnp.linalg.norm(direction)


def pixel_coordinates(camera: Camera) -> Int[Array, "num_pixels 2"]:
    """All `(column, row)` pixels in row-major order, shape `(height * width, 2)`, int32.

    `jax.vmap` a per-pixel function over them and reshape to `(height, width, ...)`.
    """
    rows, columns = np.mgrid[0 : camera.height, 0 : camera.width]
    return jnp.asarray(np.stack([columns.ravel(), rows.ravel()], axis=1), jnp.int32)


def look_at(origin: ArrayOrSequence, target: ArrayOrSequence, up: ArrayOrSequence) -> np.ndarray:
    """Mitsuba's `Transform4f.look_at`: camera-to-world 4x4 (host float64 array).

    The camera sits at `origin` (3,) and looks at `target` (3,); local +z is the viewing
    direction, local +y the component of `up` (3,) orthogonal to it, local +x = cross(up, z)
    (which the camera maps to the image's left).
    """
    origin, target, up = (np.asarray(v, np.float64) for v in (origin, target, up))
    direction = target - origin
    if np.linalg.norm(direction) == 0.0:
        raise ValueError("look_at: origin and target coincide.")
    direction /= np.linalg.norm(direction)
    left = np.cross(up, direction)
    if np.linalg.norm(left) == 0.0:
        raise ValueError("look_at: up is parallel to the viewing direction.")
    left /= np.linalg.norm(left)
    new_up = np.cross(direction, left)
    matrix = np.eye(4)
    matrix[:3, 0], matrix[:3, 1], matrix[:3, 2], matrix[:3, 3] = left, new_up, direction, origin
    return matrix
