"""Argument checking, key handling and integer-to-float conversion shared by the point sets."""

import functools
import inspect
import numbers
import operator

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, UInt32

from ._hash import triple32

MAX_POINTS = 2**32  # indices are uint32


def as_index(name: str, value) -> int:
    """`value` as a Python int when it is integer-like (`operator.index`: a Python or NumPy
    integer, or a concrete integer scalar array); `ValueError` for bool, floats (2.5 or 2.0) and
    everything else, raised at trace time.
    """
    # bool has `__index__` too, but `True` as a count is a bug, not the number 1.
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be an int, got {value!r}.")
    try:
        return operator.index(value)
    except TypeError:
        raise ValueError(f"{name} must be an int, got {value!r}.") from None
    except jax.errors.ConcretizationTypeError:
        raise ValueError(
            f"{name} must be a static int (it fixes an array shape), got a traced value."
        ) from None


def check_count(name: str, value, *, maximum: int | None = None) -> int:
    """A static, non-negative integer (integer-like values accepted, see `as_index`) as a Python
    int (trace-time `ValueError` otherwise)."""
    value = as_index(name, value)
    if value < 0:
        raise ValueError(f"{name} must be non-negative, got {value}.")
    if maximum is not None and value > maximum:
        raise ValueError(f"{name} must be at most {maximum}, got {value}.")
    return value


def resolve_dtype(dtype):
    """`None` means the canonical default float (float64 only under x64)."""
    default = jnp.zeros(()).dtype
    dtype = default if dtype is None else jnp.dtype(dtype)
    if dtype not in (jnp.dtype(jnp.float32), jnp.dtype(jnp.float64)):
        raise ValueError(f"dtype must be float32 or float64, got {dtype}.")
    if dtype == jnp.dtype(jnp.float64) and not jax.config.jax_enable_x64:
        raise ValueError("dtype float64 needs x64 (jax.config.update('jax_enable_x64', True)).")
    return dtype


def resolve_start(start, num_points: int) -> tuple[UInt32[Array, ""], int | None]:
    """The first index as a uint32 scalar, plus its Python value when static (else `None`)."""
    if isinstance(start, numbers.Integral) and not isinstance(start, bool):
        start = int(start)
        if start < 0 or start + num_points > MAX_POINTS:
            raise ValueError(
                f"start={start} with num_points={num_points} leaves the index range [0, 2**32)."
            )
        return jnp.asarray(start, jnp.uint32), start
    start = jnp.asarray(start)
    if start.shape != () or not jnp.issubdtype(start.dtype, jnp.integer):
        raise ValueError(f"start must be an integer scalar, got {start.dtype}{list(start.shape)}.")
    return start.astype(jnp.uint32), None


def indices(start: UInt32[Array, ""], num_points: int) -> UInt32[Array, " {num_points}"]:
    return start + jnp.arange(num_points, dtype=jnp.uint32)


def check_key(key) -> Array:
    """`key` itself if it is one typed key (any implementation) or one legacy raw key.

    A legacy raw key is a uint32 array of the default implementation's key shape (`(2,)` for
    threefry). Raises `TypeError` for what is not an array at all (a Python int seed, None) and
    `ValueError` for an array of the wrong dtype or shape; both say to use `jax.random.key(seed)`.
    Checked at trace time.
    """
    if not isinstance(key, (jax.Array, np.ndarray)):
        hint = (
            f"jax.random.key({key})"
            if isinstance(key, numbers.Integral)
            else "jax.random.key(seed)"
        )
        raise TypeError(
            f"key must be a JAX key such as {hint}, got the {type(key).__name__} {key!r}."
        )
    key = jnp.asarray(key) if isinstance(key, np.ndarray) else key
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        if key.shape != ():
            raise ValueError(
                f"expected a single key, got a key array of shape {key.shape}; "
                "index it or pass jax.random.key(seed)."
            )
        return key
    raw_shape = jax.eval_shape(jax.random.PRNGKey, 0).shape
    if key.dtype != jnp.uint32 or key.shape != raw_shape:
        # Under `jit` a Python int seed arrives as an integer scalar: say what it probably was.
        seed = key.shape == () and jnp.issubdtype(key.dtype, jnp.integer)
        raise ValueError(
            "key must be a typed key from jax.random.key(seed) (any implementation), or a legacy "
            f"uint32 key of shape {raw_shape} from jax.random.PRNGKey(seed); "
            f"got {key.dtype}{list(key.shape)}{' (a seed?)' if seed else ''}."
        )
    return key


def key_seeds(key, salt: int) -> UInt32[Array, "2"]:
    """Two well-mixed uint32 words from all words of one key (typed or legacy) and a salt.

    Distinct salts give unrelated streams from one key, so the parts of a point set (jitter,
    permutation, shift, scramble) never reuse randomness.
    """
    key = check_key(key)
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        words = jax.random.key_data(key).reshape(-1)
    else:
        words = key
    words = words.astype(jnp.uint32)
    first = triple32(jnp.asarray(np.uint32((0x85EBCA6B * (2 * salt + 1)) & 0xFFFFFFFF)))
    second = triple32(jnp.asarray(np.uint32((0xC2B2AE35 * (2 * salt + 2)) & 0xFFFFFFFF)))
    for index in range(words.shape[0]):
        first = triple32(first ^ words[index])
        second = triple32(second + words[index] + first)
    return jnp.stack([first, triple32(second ^ jnp.uint32(0x27D4EB2F))])


def _to_float(words: UInt32[Array, "*shape"], dtype) -> Array:
    """Exact uint32 -> float conversion through int32, which CPUs convert with vector
    instructions (unsigned conversions are scalarised on x86 without AVX-512)."""
    signed = jax.lax.bitcast_convert_type(words ^ jnp.uint32(0x80000000), jnp.int32)
    return signed.astype(dtype) + jnp.asarray(2.0**31, dtype)


def bits_to_unit(bits: UInt32[Array, "*shape"], dtype) -> Array:
    """uint32 words to floats in [0, 1): exact, and never rounded up to 1.

    float32 keeps the top 24 bits (its full significand); float64 keeps all 32 bits.
    """
    if dtype == jnp.dtype(jnp.float32):
        top = jax.lax.bitcast_convert_type(bits >> 8, jnp.int32)  # < 2**24: exact in float32
        return top.astype(dtype) * jnp.asarray(2.0**-24, dtype)
    return _to_float(bits, dtype) * jnp.asarray(2.0**-32, dtype)


def two_words_to_unit(high: UInt32[Array, "*shape"], low: UInt32[Array, "*shape"], dtype) -> Array:
    """A float64 in [0, 1) with 53 random bits (32 from `high`, 21 from `low`); float32 uses
    `high` only."""
    if dtype == jnp.dtype(jnp.float32):
        return bits_to_unit(high, dtype)
    low_bits = jax.lax.bitcast_convert_type(low >> 11, jnp.int32).astype(dtype)
    return _to_float(high, dtype) * jnp.asarray(2.0**-32, dtype) + low_bits * jnp.asarray(
        2.0**-53, dtype
    )


def below_one(values: Array) -> Array:
    """Clamps values that rounded up to 1 onto the largest float below 1."""
    return jnp.minimum(
        values, jnp.asarray(np.nextafter(np.array(1, values.dtype), 0), values.dtype)
    )


def _is_key_like(value) -> bool:
    return isinstance(value, (jax.Array, np.ndarray, jax.core.Tracer)) and (
        jnp.issubdtype(value.dtype, jax.dtypes.prng_key) or value.dtype == jnp.uint32
    )


def mark(independent_samples: bool):
    """Sets the `independent_samples` attribute read by `jaxmc.integrate`, and makes a call whose
    arguments do not fit the signature because the key was left out (`sobol(16, 2)`) say so.

    Without the key, Python's own message is "missing ... 'dimension'", which points away from
    the mistake. The signature is only bound when the call itself fails to bind.
    """

    def decorate(function):
        signature = inspect.signature(function)

        @functools.wraps(function)
        def point_set(*args, **kwargs):
            try:
                signature.bind(*args, **kwargs)
            except TypeError as error:
                first = args[0] if args else kwargs.get("key")
                if not _is_key_like(first):
                    raise TypeError(
                        f"{function.__name__}(key, num_points, dimension, ...): the first "
                        "argument must be a typed key jax.random.key(seed), got the "
                        f"{type(first).__name__} {first!r} (was the key left out? e.g. "
                        f"points.{function.__name__}(jax.random.key(0), 16, 2)); {error}"
                    ) from error
                raise
            return function(*args, **kwargs)

        point_set.independent_samples = independent_samples
        return point_set

    return decorate
