"""Path guiding: a learned spatio-directional sampling distribution inside the path tracer.

At every non-Dirac vertex the guided integrator draws the next direction from a one-sample
mixture of the material's own sampling (probability 1 - alpha) and a learned directional density
of the cell of a spatial tree that holds the vertex (probability alpha), and weighs the sample by
the mixture's density, in the path throughput and in the next-event MIS weights. The material's
component keeps full support, so every pixel stays an unbiased estimate whatever was learned.

The guide (`Guide`) is a pytree: a kd-tree (`SpatialTree`, cut at sample medians, so
cells are small where path vertices pile up) and, per leaf, one member of a batched directional
family (default `jaxmc.learn.VonMisesFisherMixture`, fitted by weighted EM) with its selection
probability. `fit_guide` refits both from `GuideSamples` (vertex, sampled direction, its density
and the radiance the rest of the path brought back along it), recorded by the training passes
of `render_guided`. See docs/guide.md.
"""

import dataclasses
import math
from collections.abc import Callable
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from .. import warp
from .._distributions._base import safe_divide
from .._learn._families import sample_vmf_lobe
from ..learn import VonMisesFisherMixture
from ._film import pixel_grid, render_passes, resolve_points
from ._path import PathSteps, VertexRecord, check_path_options
from ._scene import Scene, material_eval, material_pdf, material_sample

DEFAULT_SELECTIONS = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8)
"""Candidate probabilities of sampling the guide in a cell (chosen per cell by `fit_guide`)."""


# --------------------------------------------------------------------------------------------
# The spatial tree.


class SpatialTree(eqx.Module):
    """A complete kd-tree of static `depth` over R^k: `2**depth` leaves.

    Node `i` (level order, root 0, children `2i + 1`, `2i + 2`) sends a point `x` right when
    `x[axis[i]] > split[i]`. Built by `build_tree` at sample medians (without ties, each leaf
    holds the same number of the building points).

    Attributes:
        axis: split axis per inner node, int32 `(2**depth - 1,)`.
        split: split coordinate per inner node, `(2**depth - 1,)`.
        depth: number of levels (static).
    """

    axis: Int[Array, " nodes"]
    split: Float[Array, " nodes"]
    depth: int = eqx.field(static=True)

    @property
    def num_leaves(self) -> int:
        return 2**self.depth

    def leaf(self, x: Float[Array, " k"]) -> Int[Array, ""]:
        """Index in [0, 2**depth) of the leaf that holds the point `x` `(k,)`."""
        node = jnp.zeros((), jnp.int32)
        for _ in range(self.depth):  # static depth: a few comparisons, no loop in the program
            right = x[self.axis[node]] > self.split[node]
            node = 2 * node + 1 + right.astype(jnp.int32)
        return node - (2**self.depth - 1)


def build_tree(points: Float[Array, "m k"], depth: int) -> tuple[SpatialTree, Array]:
    """The kd-tree of `points` `(m, k)` cut at medians, and each leaf's centroid
    `(2**depth, k)` (zeros for an empty leaf).

    Each node splits its points at the median along the axis of their widest extent (the
    midpoint of the two middle values), and points go to the children by value, exactly as
    `SpatialTree.leaf` sends them, so the tree partitions the points it was built from as it
    will partition every later point. Without ties every leaf holds the same number of them;
    points tied at a median (vertices of one wall, one normal class) stay together, so some
    leaves hold more. Level by level, no Python loop over points.
    """
    m, k = points.shape
    if m < 2 * 2**depth:
        raise ValueError(
            f"build_tree needs at least 2 * 2**depth = {2 * 2**depth} points, got {m}."
        )
    node = jnp.zeros((m,), jnp.int32)
    ones = jnp.ones((m,), jnp.int32)
    axes, splits = [], []
    for level in range(depth):
        nodes = 2**level
        low = jax.ops.segment_min(points, node, nodes)
        high = jax.ops.segment_max(points, node, nodes)
        axis = jnp.argmax(high - low, axis=-1).astype(jnp.int32)  # (nodes,)
        coordinate = jnp.take_along_axis(points, axis[node][:, None], axis=1)[:, 0]
        order = jnp.lexsort((coordinate, node))  # by node, then coordinate
        ranked = coordinate[order]
        count = jax.ops.segment_sum(ones, node, nodes)
        middle = jnp.cumsum(count) - count + count // 2
        below = ranked[jnp.clip(middle - 1, 0, m - 1)]
        above = ranked[jnp.clip(middle, 0, m - 1)]
        split = jnp.where(count >= 2, 0.5 * (below + above), jnp.inf).astype(points.dtype)
        axes.append(axis)
        splits.append(split)
        node = 2 * node + (coordinate > split[node]).astype(jnp.int32)
    tree = SpatialTree(jnp.concatenate(axes), jnp.concatenate(splits), depth)
    leaves = 2**depth
    total = jax.ops.segment_sum(points, node, leaves)
    count = jax.ops.segment_sum(ones, node, leaves)
    centroids = total / jnp.maximum(count, 1)[:, None].astype(points.dtype)
    return tree, centroids


# --------------------------------------------------------------------------------------------
# The guide.


class VMFLobes(eqx.Module):
    """A `VonMisesFisherMixture` in the form the path tracer evaluates per vertex: unit means,
    concentrations, log weight + log normaliser and the weights' CDF precomputed (a member's
    `log_pdf` would redo the softmax, the bounded kappa and the normaliser at every call).

    Attributes:
        mean: unit mean directions `(K, 3)`.
        kappa: concentrations `(K,)`.
        log_scale: log weight + log normaliser per lobe `(K,)`.
        cdf: cumulative weights `(K,)` (last entry 1).
    """

    mean: Float[Array, "K 3"]
    kappa: Float[Array, " K"]
    log_scale: Float[Array, " K"]
    cdf: Float[Array, " K"]

    @classmethod
    def of(cls, mixture: VonMisesFisherMixture) -> "VMFLobes":
        """The evaluation form of `mixture` (unbatched)."""
        from .._learn._families import _log_vmf_normaliser

        weights = mixture.weights
        kappa = mixture.kappa
        log_scale = jnp.log(weights) + _log_vmf_normaliser(kappa)
        cdf = jnp.cumsum(weights)
        return cls(mixture.mean, kappa, log_scale, cdf / cdf[-1])

    def pdf(self, w: Float[Array, "3"]) -> Float[Array, ""]:
        """Density per unit solid angle at the unit vector `w` `(3,)`."""
        # By component: a batched `mean @ w` is a reduction over a minor axis of 3, several
        # times the arithmetic's cost on XLA:CPU.
        cosine = self.mean[:, 0] * w[0] + self.mean[:, 1] * w[1] + self.mean[:, 2] * w[2]
        return jnp.sum(jnp.exp(self.log_scale + self.kappa * (cosine - 1.0)))

    def sample(self, u: Float[Array, "2"]) -> Float[Array, "3"]:
        """A unit vector `(3,)`: `u[0]` picks the lobe and is reused for its cosine, `u[1]`
        is the azimuth (as `VonMisesFisherMixture.sample`)."""
        k = self.cdf.shape[0]
        index = jnp.minimum(jnp.sum(self.cdf <= u[0]), k - 1)
        below = jnp.where(index > 0, self.cdf[jnp.maximum(index - 1, 0)], 0.0)
        reused = jnp.clip(safe_divide(u[0] - below, self.cdf[index] - below), 0.0, 1.0)
        return sample_vmf_lobe(self.mean[index], self.kappa[index], reused, u[1])


def evaluation_form(directional: Any) -> Any:
    """What the path tracer evaluates for a (batched) directional family: `VMFLobes` for a
    `VonMisesFisherMixture`, the family itself for any other (which then needs `pdf` and
    `sample`)."""
    if isinstance(directional, VonMisesFisherMixture):
        return jax.vmap(VMFLobes.of)(directional)
    return directional


class Guide(eqx.Module):
    """A spatio-directional sampling distribution: a `SpatialTree` and one directional density
    per leaf (solid-angle measure on the unit sphere, world frame).

    Attributes:
        tree: the `SpatialTree`.
        directional: a batched directional family, every array leaf with a leading axis of
            `tree.num_leaves` (e.g. `VonMisesFisherMixture`s stacked with `jax.vmap`). A member
            needs `sample(u (2,)) -> (3,)` and `pdf(w (3,)) -> ()`.
        selection: probability of sampling the guide in each leaf, `(num_leaves,)` in [0, 1)
            (0 where the leaf is untrained).
        sampler: `evaluation_form(directional)`, what the path tracer evaluates (None: set
            from `directional`).
        class_scale: the spatial key's orientation scale (see `spatial_key`).
    """

    tree: SpatialTree
    directional: Any
    selection: Float[Array, " leaves"]
    sampler: Any = None
    class_scale: Float[Array, ""] = None

    def __init__(self, tree, directional, selection, sampler=None, class_scale=None):
        self.tree, self.directional, self.selection = tree, directional, selection
        self.sampler = evaluation_form(directional) if sampler is None else sampler
        self.class_scale = jnp.zeros((), selection.dtype) if class_scale is None else class_scale

    def key(self, x: Float[Array, "3"], normal: Float[Array, "3"]) -> Float[Array, "4"]:
        """The tree's coordinates of a vertex: `spatial_key(x, normal, class_scale)`."""
        return spatial_key(x, normal, self.class_scale)

    def at(self, x: Float[Array, "3"], normal: Float[Array, "3"]) -> tuple[Any, Float[Array, ""]]:
        """`(directional density, selection probability)` of the cell holding the vertex at `x`
        `(3,)` with unit geometric `normal` `(3,)`; the density in its fitted form."""
        return self.at_key(self.key(x, normal))

    def at_key(self, key: Float[Array, "4"]) -> tuple[Any, Float[Array, ""]]:
        """`at` for tree coordinates `key` `(4,)`."""
        leaf = self.tree.leaf(key)
        member = jax.tree.map(lambda a: a[leaf], self.directional)
        return member, self.selection[leaf]

    def sampler_at(
        self, x: Float[Array, "3"], normal: Float[Array, "3"]
    ) -> tuple[Any, Float[Array, ""]]:
        """`at`, with the density in its evaluation form (`sampler`)."""
        leaf = self.tree.leaf(self.key(x, normal))
        table = pack_cells(self.sampler, self.selection)
        if table is None:
            member = jax.tree.map(lambda a: a[leaf], self.sampler)
            return member, self.selection[leaf]
        # One gather of the packed row: gathering each leaf array by the tree's index cost the
        # guided tracer 1.4-1.6x the unguided time per sample against 1.3-1.4x packed
        # (interleaved runs, Cornell box 128^2, 64 spp); without any lookup it is 1.04x. The
        # table is built in the program (a few hundred floats), not stored beside `sampler`.
        row = table[leaf]
        leaves, treedef = jax.tree.flatten(self.sampler)
        parts, offset = [], 0
        for array in leaves:
            size = int(np.prod(array.shape[1:]))
            parts.append(row[offset : offset + size].reshape(array.shape[1:]))
            offset += size
        return jax.tree.unflatten(treedef, parts), row[offset]


def pack_cells(sampler: Any, selection: Array) -> Array | None:
    """`sampler`'s array leaves and `selection` side by side, one row per cell
    `(num_leaves, F)`; None when the leaves are not all floating of `selection`'s dtype."""
    leaves = jax.tree.leaves(sampler)
    if not all(isinstance(a, jax.Array) and a.dtype == selection.dtype for a in leaves):
        return None
    count = selection.shape[0]
    return jnp.concatenate([a.reshape(count, -1) for a in leaves] + [selection[:, None]], -1)


def normal_class(normal: Float[Array, "3"]) -> Int[Array, ""]:
    """Which of the 6 cube-map faces a unit `normal` `(3,)` points to: 2 * axis + (negative)."""
    # Written out (argmax's first-maximum rule) rather than argmax / gather on a minor axis of
    # 3: the lookup runs at every vertex of the guided path tracer.
    a0, a1, a2 = jnp.abs(normal[0]), jnp.abs(normal[1]), jnp.abs(normal[2])
    first = (a0 >= a1) & (a0 >= a2)
    second = ~first & (a1 >= a2)
    axis = jnp.where(first, 0, jnp.where(second, 1, 2)).astype(jnp.int32)
    component = jnp.where(first, normal[0], jnp.where(second, normal[1], normal[2]))
    return 2 * axis + (component < 0).astype(jnp.int32)


# A fixed generic mixing of the coordinates: the tree's keys of distinct points on one plane
# (a wall, all at y = -1) differ in every coordinate, so a median never falls inside a run of
# ties, which would send every tied point one way and leave the other child empty.
_MIX = np.array([[0.0, 0.61, 0.37], [0.53, 0.0, 0.29], [0.41, 0.23, 0.0]]) * 1e-3


def spatial_key(
    x: Float[Array, "3"], normal: Float[Array, "3"], class_scale: Float[Array, ""]
) -> Float[Array, "4"]:
    """A vertex's coordinates for the spatial tree `(4,)`: its position, slightly mixed (x +
    1e-3 M x for a fixed generic M, so points of one plane are not tied), and `class_scale *
    normal_class(normal) + sum(x)`. With `class_scale` above 4 times the scene's extent the
    tree splits by orientation first (the classes' ranges do not overlap), so no cell mixes the
    two walls of a corner (whose incident light differs: one lobe cannot serve both), and a
    split inside one class is a plane cut rather than a tie."""
    dtype = x.dtype
    # By component (constants folded): a batched matrix product or sum over a minor axis of 3
    # costs several times this arithmetic on XLA:CPU, and the key is built at every vertex.
    mixed = [
        x[i] + sum(float(_MIX[i, j]) * x[j] for j in range(3) if _MIX[i, j] != 0.0)
        for i in range(3)
    ]
    face = normal_class(normal).astype(dtype)
    orientation = jnp.asarray(class_scale, dtype) * face + (x[0] + x[1] + x[2])
    return jnp.stack([*mixed, orientation])


def fibonacci_directions(count: int) -> np.ndarray:
    """`count` nearly evenly spread unit vectors `(count, 3)` (a Fibonacci spiral)."""
    index = np.arange(count) + 0.5
    z = 1.0 - 2.0 * index / count
    phi = np.pi * (1.0 + 5.0**0.5) * index
    radius = np.sqrt(1.0 - z * z)
    return np.stack([radius * np.cos(phi), radius * np.sin(phi), z], axis=-1)


def default_directional(components: int = 4, kappa: float = 3.0, *, max_kappa: float = 1e3,
                        dtype=None) -> VonMisesFisherMixture:  # fmt: skip
    """A `VonMisesFisherMixture` of `components` equal lobes of concentration `kappa` pointing
    in Fibonacci directions: the starting point of every leaf before it has seen samples."""
    dtype = jnp.zeros((), dtype).dtype
    return VonMisesFisherMixture.from_moments(
        jnp.full((components,), 1.0 / components, dtype),
        jnp.asarray(fibonacci_directions(components), dtype),
        jnp.full((components,), kappa, dtype),
        max_kappa=max_kappa,
    )


def initial_guide(directional: Any, depth: int, dtype=None) -> Guide:
    """The untrained guide: a tree of `depth` levels whose leaves all hold `directional` (an
    unbatched member) with selection probability 0 (pure material sampling)."""
    dtype = jnp.zeros((), dtype).dtype
    nodes = 2**depth - 1
    tree = SpatialTree(jnp.zeros((nodes,), jnp.int32), jnp.full((nodes,), jnp.inf, dtype), depth)
    stacked = jax.tree.map(lambda a: jnp.broadcast_to(a, (2**depth,) + jnp.shape(a)), directional)
    return Guide(tree, stacked, jnp.zeros((2**depth,), dtype))


class GuideSamples(NamedTuple):
    """Training data of a guide: one row per shaded path vertex, `(n, ...)`.

    Attributes:
        position: the vertex `(n, 3)`.
        normal: its unit geometric normal on the viewer's side `(n, 3)`.
        direction: the direction sampled there `(n, 3)` (world frame).
        value: the target density's unnormalised value along it `(n,)`: the radiance the rest
            of the path brought back along `direction` (channel mean) times the cosine at the
            vertex.
        pdf: the solid-angle density `direction` was sampled with `(n,)`.
        material_pdf: the material's own sampling density at `direction` `(n,)`.
        f: the BRDF's channel mean at `direction` `(n,)`.
        valid: whether the row is a real sample `(n,)`.
    """

    position: Array
    normal: Array
    direction: Array
    value: Array
    pdf: Array
    material_pdf: Array
    f: Array
    valid: Array


def samples_from_records(
    records: VertexRecord, alive: Array, *, direct: bool = False
) -> GuideSamples:
    """`GuideSamples` of one path from its per-step `VertexRecord`s (leading axis the steps)
    and per-step `alive` masks `(steps,)`: the radiance a direction brought back is the sum of
    the later steps' increments over the throughput after the vertex (channel by channel, so
    the vertex's own weight and roulette factor cancel)."""
    increment = jnp.where(alive[:, None], records.increment, 0.0)
    after = jnp.cumsum(increment[::-1], axis=0)[::-1] - increment  # later steps only
    if not direct:
        # The emission the next step finds along the direction is next-event estimation's
        # job (its MIS share apart): leave it out, so the guide learns the rest.
        emitted = jnp.where(alive[:, None], records.emitted, 0.0)
        after = after - jnp.concatenate([emitted[1:], jnp.zeros_like(emitted[:1])])
    incident = safe_divide(after, records.throughput)
    incident = jnp.where(records.throughput > 0, incident, 0.0)
    value = jnp.mean(incident, axis=-1) * records.cosine
    valid = records.valid & alive & jnp.isfinite(value)
    return GuideSamples(
        records.position, records.normal, records.direction, jnp.where(valid, value, 0.0),
        jnp.where(valid, records.pdf, 1.0), jnp.where(valid, records.material_pdf, 0.0),
        jnp.where(valid, records.f, 0.0), valid,
    )  # fmt: skip


def vmf_map_step(
    mixture: VonMisesFisherMixture,
    direction: Float[Array, "n 3"],
    value: Float[Array, " n"],
    pdf: Float[Array, " n"],
    *,
    strength: float = 2.0,
    weight_prior: float = 0.05,
) -> VonMisesFisherMixture:
    """One weighted EM step for a `VonMisesFisherMixture` with priors (a MAP step), for the
    heavy-tailed weights value / pdf of single-path radiance estimates.

    The weights are rescaled to sum to their effective sample count n_e = (sum w)^2 / sum w^2,
    so the priors weigh against how much the data really says: each lobe's mean cosine r is
    shrunk toward 0 (a uniform lobe) as `(r M + 0 * strength) / (M + strength)` (M its share
    of n_e), and its weight is `(M + weight_prior) / (n_e + K weight_prior)`. Without them a
    lobe collapses onto one lucky sample (kappa at its bound, a large weight), which wastes the
    guide's samples. Samples of zero value carry no weight; with none, the mixture is kept.
    Shapes: `direction` `(n, 3)`, `value`, `pdf` `(n,)`.
    """
    weight = jnp.where((pdf > 0) & (value > 0), value / jnp.where(pdf > 0, pdf, 1.0), 0.0)
    total = jnp.sum(weight)
    has_data = total > 0
    effective = total**2 / jnp.maximum(jnp.sum(weight**2), jnp.finfo(weight.dtype).tiny)
    weight = jnp.where(has_data, weight / jnp.where(has_data, total, 1.0) * effective, 0.0)
    log_resp = (
        jax.vmap(mixture.component_log_pdf)(direction) + jax.nn.log_softmax(mixture.logits)[None, :]
    )
    resp = jax.nn.softmax(log_resp, axis=-1) * weight[:, None]  # (n, K)
    mass = jnp.sum(resp, axis=0)
    k = mass.shape[0]
    weights = (mass + weight_prior) / (jnp.sum(mass) + k * weight_prior)
    resultant = resp.T @ direction
    length = jnp.linalg.norm(resultant, axis=-1)
    r = jnp.clip(length / (mass + strength), 1e-6, 1 - 1e-6)
    kappa = jnp.clip(r * (3 - r**2) / (1 - r**2), mixture.min_kappa, mixture.max_kappa)
    good = length > 0
    mean = jnp.where(good[:, None], resultant / jnp.where(good, length, 1.0)[:, None],
                     mixture.mean)  # fmt: skip
    fitted = VonMisesFisherMixture.from_moments(
        weights, mean, kappa, mixture.min_kappa, mixture.max_kappa
    )
    return jax.tree.map(lambda new, old: jnp.where(has_data, new, old), fitted, mixture)


def _update_vmf(member, direction, value, pdf, iterations: int):
    def one(mixture, _):
        return vmf_map_step(mixture, direction, value, pdf), None

    return jax.lax.scan(one, member, None, length=iterations)[0]


def _check_selections(selections: tuple[float, ...]) -> None:
    if not all(0.0 <= a < 1.0 for a in selections) or 0.0 not in selections:
        raise ValueError(
            f"selections must lie in [0, 1) (the material keeps support) and include 0, got "
            f"{selections}."
        )


def fit_guide(
    guide: Guide,
    samples: GuideSamples,
    key,
    *,
    update: Callable | None = None,
    iterations: int = 4,
    build_points: int | None = None,
    capacity: float = 1.0,
    min_samples: int = 32,
    selections: tuple[float, ...] = DEFAULT_SELECTIONS,
) -> Guide:
    """The guide refitted to `samples` (flattened to `(n, ...)`); traceable (`jax.jit` it).

    1. A new tree of `guide.tree.depth` levels is built at the medians of the `spatial_key`s
       (position and normal class) of `build_points` (default `min(n, 64 * leaves)`) valid
       vertices drawn uniformly.
    2. Each new leaf starts from the old guide's density at its centroid (warm start).
    3. The samples are sorted into the leaves, at most `capacity * n / leaves` per leaf
       (a random subset beyond), and split at random in two halves. On the first, each leaf's
       density is refitted by `update(member, directions (c, 3), values (c,), pdfs (c,)) ->
       member` (default: `iterations` MAP EM steps of a `VonMisesFisherMixture`,
       `vmf_map_step`: the forward-KL fit to value / pdf).
    4. On the second half, each leaf's selection probability is the one of `selections` with
       the least estimated second moment of the one-sample mixture, sum g^2 / (p p_alpha)
       (g = f * value the integrand, p the density it was drawn with, p_alpha = alpha
       p_guide + (1 - alpha) p_material); 0 in leaves with fewer than `min_samples` samples of
       non-zero value. Where the guide cannot help, that is 0 (pure material sampling).
    """
    _check_selections(selections)
    flat = jax.tree.map(lambda a: a.reshape((-1,) + a.shape[samples.valid.ndim :]), samples)
    n = flat.valid.shape[0]
    depth = guide.tree.depth
    leaves = 2**depth
    if build_points is None:
        build_points = min(n, 64 * leaves)
    build_points = max(2 * leaves, build_points)
    key_build, key_order = jax.random.split(key)
    any_valid = jnp.any(flat.valid)
    chance = jnp.where(any_valid, flat.valid, True).astype(flat.position.dtype)
    chosen = jax.random.choice(key_build, n, (build_points,), p=chance / jnp.sum(chance))
    inside_positions = jnp.where(flat.valid[:, None], flat.position, flat.position[chosen[0]])
    extent = jnp.max(jnp.max(inside_positions, axis=0) - jnp.min(inside_positions, axis=0))
    class_scale = (8.0 * extent + 1.0).astype(flat.position.dtype)
    keys = jax.vmap(spatial_key, in_axes=(0, 0, None))(flat.position, flat.normal, class_scale)
    tree, centroids = build_tree(keys[chosen], depth)

    def old_density(centroid):
        # The old guide's cell at the centroid (its classes rescaled to the old tree's keys).
        rest = jnp.sum(centroid[:3])
        face = jnp.round((centroid[3] - rest) / class_scale)
        orientation = guide.class_scale * face + rest
        return guide.at_key(jnp.concatenate([centroid[:3], orientation[None]]))[0]

    start = jax.vmap(old_density)(centroids)

    leaf = jax.vmap(tree.leaf)(keys)
    leaf = jnp.where(flat.valid, leaf, leaves)  # invalid rows sort last
    # One sort: by leaf, at random within a leaf (so a capped leaf keeps a random subset).
    jitter = jax.random.uniform(key_order, (n,), flat.position.dtype, maxval=0.5)
    order = jnp.argsort(leaf.astype(flat.position.dtype) + jitter)
    counts = jnp.bincount(leaf, length=leaves + 1)[:leaves]
    first = jnp.cumsum(counts) - counts
    per_leaf = 2 * max(1, math.ceil(capacity * n / leaves / 2))
    slot = jnp.arange(per_leaf)
    rows = order[jnp.minimum(first[:, None] + slot[None, :], n - 1)]  # (leaves, per_leaf)
    inside = slot[None, :] < counts[:, None]
    take = lambda a, fill: jnp.where(  # noqa: E731
        inside.reshape(inside.shape + (1,) * (a.ndim - 1)), a[rows], fill
    )
    value, pdf = take(flat.value, 0.0), take(flat.pdf, 1.0)
    material, f = take(flat.material_pdf, 0.0), take(flat.f, 0.0)
    direction = flat.direction[rows]
    # The shuffled order makes even and odd slots two random halves.
    fit_half, choose_half = slice(0, None, 2), slice(1, None, 2)

    if update is None:

        def update(member, d, v, p):
            return _update_vmf(member, d, v, p, iterations)

    directional = jax.vmap(update)(
        start, direction[:, fit_half], value[:, fit_half], pdf[:, fit_half]
    )

    held = (direction[:, choose_half], value[:, choose_half] * f[:, choose_half],
            pdf[:, choose_half], material[:, choose_half])  # fmt: skip

    def second_moments(member, d, g, p, p_material):
        p_guide = jax.vmap(member.pdf)(d)
        alphas = jnp.asarray(selections, p.dtype)[:, None]
        mixture = alphas * p_guide[None, :] + (1 - alphas) * p_material[None, :]
        # A held-out sample the candidate mixture could not draw (density 0, g > 0): infinite.
        ratio = (g**2 / p)[None, :] / jnp.where(mixture > 0, mixture, 1.0)
        ratio = jnp.where((g > 0)[None, :], ratio, 0.0)
        return jnp.sum(jnp.where((g > 0)[None, :] & (mixture <= 0), jnp.inf, ratio), axis=1)

    moments = jax.vmap(second_moments)(directional, *held)  # (leaves, len(selections))
    best = jnp.asarray(selections, guide.selection.dtype)[jnp.argmin(moments, axis=1)]
    trained = jnp.sum(value > 0, axis=1) >= min_samples
    chance = jnp.where(trained, best, 0.0).astype(guide.selection.dtype)
    return Guide(tree, directional, chance, class_scale=class_scale)


# --------------------------------------------------------------------------------------------
# The guided integrator.


_ONE_BELOW = {
    jnp.dtype(jnp.float32): float(1.0 - np.finfo(np.float32).epsneg),
    jnp.dtype(jnp.float64): float(1.0 - np.finfo(np.float64).epsneg),
}


def guided_bounce_dimension(scene: Scene) -> int:
    """Uniforms one guided bounce reads: light (3, with lights), the direction (max(material's,
    2); its first also makes the technique choice), roulette (1). The unguided bounce's count
    for materials that read at least 2."""
    from ._path import bounce_dimension

    return bounce_dimension(scene, "path") + max(0, 2 - scene.material_dimension)


class GuidedSteps(PathSteps):
    """`PathSteps` of the `"path"` integrator whose directions come from the one-sample mixture
    `alpha * guide + (1 - alpha) * material` (alpha the guide's selection probability in the
    vertex's cell, 0 at Dirac vertices), weighed by the mixture's density everywhere (throughput,
    both MIS weights). Per bounce: light (3), direction (its first uniform also chooses the
    technique), roulette (1)."""

    def __init__(self, scene: Scene, guide: Guide, max_depth: int, rr: str, rr_depth: int):
        super().__init__(scene, "path", max_depth, rr, rr_depth)
        self.guide = guide
        self.step_dimension = guided_bounce_dimension(scene)

    def _mixture(self, at):
        # The light sample's MIS weight and the direction sample of one vertex share a lookup.
        cached = getattr(self, "_cached", None)
        if cached is not None and cached[0] is at:
            return cached[1]
        member, alpha = self.guide.sampler_at(at.position, at.normal)
        alpha = jnp.where(at.is_delta, 0.0, alpha).astype(at.position.dtype)
        self._cached = (at, (member, alpha))
        return member, alpha

    def _density(self, at, member, alpha, wi):
        guide_pdf = member.pdf(warp.to_world(at.frame, wi)).astype(wi.dtype)
        brdf_pdf = material_pdf(self.scene, at.material, at.wo, wi).astype(wi.dtype)
        return alpha * guide_pdf + (1.0 - alpha) * brdf_pdf

    def technique_pdf(self, at):
        member, alpha = self._mixture(at)
        return lambda wi: self._density(at, member, alpha, wi)

    def sample_direction(self, at, u_k):
        scene, dtype = self.scene, at.position.dtype
        light_dim = self.light_dimension
        u_dir = u_k[light_dim : light_dim + max(scene.material_dimension, 2)]
        member, alpha = self._mixture(at)
        # The technique choice reuses the first direction uniform, rescaled within the chosen
        # side (so alpha = 0 gives the material exactly the uniforms `PathSteps` gives it).
        use_guide = u_dir[0] < alpha
        below = jnp.where(use_guide, 0.0, alpha)
        width = jnp.where(use_guide, alpha, 1.0 - alpha)
        first = jnp.clip(safe_divide(u_dir[0] - below, width), 0.0, _ONE_BELOW[dtype])
        first = jnp.where(alpha > 0, first, u_dir[0])
        u_dir = u_dir.at[0].set(first.astype(dtype))
        brdf = material_sample(scene, at.material, at.wo, u_dir[: scene.material_dimension])
        guided = warp.to_local(at.frame, member.sample(u_dir[:2]).astype(dtype))
        wi = jnp.where(use_guide, guided, brdf.wi.astype(dtype))
        pdf = self._density(at, member, alpha, wi)
        f = material_eval(scene, at.material, at.wo, wi).astype(dtype)
        weight = f * jnp.maximum(wi[2], 0.0) * safe_divide(jnp.ones((), dtype), pdf)
        # Where the guide is off the vertex samples its material alone: same as `PathSteps`.
        weight = jnp.where(alpha > 0, jnp.where(pdf > 0, weight, 0.0), brdf.weight.astype(dtype))
        brdf_pdf = jnp.where(
            alpha > 0, material_pdf(scene, at.material, at.wo, wi), brdf.pdf
        ).astype(dtype)
        pdf = jnp.where(alpha > 0, pdf, brdf.pdf.astype(dtype))
        return wi, weight, pdf, brdf_pdf, jnp.mean(f)


class GuidedScene(eqx.Module):
    """A `Scene` with its `Guide`: the traced argument of a guided pass (so a new guide reuses
    the compiled pass)."""

    scene: Scene
    guide: Guide

    @property
    def camera(self):
        return self.scene.camera


def guided_path_dimension(scene: Scene, max_depth: int) -> int:
    """Primary-sample-space dimension of a guided camera sample: 2 + (max_depth - 1) * bounce."""
    return 2 + (max_depth - 1) * guided_bounce_dimension(scene)


def trace_recorded(steps: PathSteps, pixel: Array, u: Array) -> tuple[Array, GuideSamples]:
    """One camera sample through `steps` with its vertices recorded: `(radiance (3,),
    GuideSamples with a leading axis of max_depth)`; `u` `(path_dimension,)`."""
    dtype = u.dtype
    width = steps.step_dimension
    state = steps.begin(pixel, u[:2])
    blocks = jnp.concatenate([u[2:], jnp.zeros(width, dtype)]).reshape(steps.max_depth, width)

    def body(carry, u_step):
        state, alive = carry
        stepped, still, record = steps.advance(state, u_step)
        state = jax.tree.map(lambda new, old: jnp.where(alive, new, old), stepped, state)
        return (state, alive & still), (record, alive)

    (state, _), (records, alive) = jax.lax.scan(body, (state, jnp.asarray(True)), blocks)
    return state.radiance, samples_from_records(records, alive)


@dataclasses.dataclass(frozen=True)
class GuidedIntegrand:
    """The guided integrator as a `_film.PixelIntegrand` over a `GuidedScene` (static options)."""

    max_depth: int
    rr: str
    rr_depth: int

    def dimension(self, scene: GuidedScene) -> int:
        return guided_path_dimension(scene.scene, self.max_depth)

    def wavefront(self, scene: GuidedScene) -> GuidedSteps:
        return GuidedSteps(scene.scene, scene.guide, self.max_depth, self.rr, self.rr_depth)

    def build(self, scene: GuidedScene) -> Callable[[Array, Array], Array]:
        steps = self.wavefront(scene)
        return lambda pixel, u: trace_recorded(steps, pixel, u)[0]


def _training_pass_impl(gscene, key, start, integrand, samples_per_pixel, points, continues, dtype):
    from ..estimators import from_contributions

    camera = gscene.camera
    steps = integrand.wavefront(gscene)
    dimension = integrand.dimension(gscene)
    indices, pixels = pixel_grid(camera)
    # Each pixel's stream, keyed as the film's passes key it (`fold_in(key, pixel index)`), so
    # a point set with `start` runs one sequence per pixel through training and rendering.
    keys = jax.vmap(lambda index: jax.random.fold_in(key, index))(indices)
    if continues:
        u = jax.vmap(lambda k: points(k, samples_per_pixel, dimension, start=start, dtype=dtype))(
            keys
        )
    else:
        u = jax.vmap(lambda k: points(k, samples_per_pixel, dimension, dtype=dtype))(keys)
    radiance, samples = jax.vmap(
        lambda pixel, u_pixel: jax.vmap(lambda v: trace_recorded(steps, pixel, v))(u_pixel)
    )(pixels, u)
    estimates = jax.vmap(from_contributions)(radiance)
    shape = (camera.height, camera.width)
    estimates = jax.tree.map(lambda leaf: leaf.reshape(shape + (leaf.shape[1:] or (1,))), estimates)
    return estimates, samples


_training_pass = jax.jit(_training_pass_impl, static_argnums=(3, 4, 5, 6, 7))
_fit_guide = jax.jit(
    fit_guide,
    static_argnames=(
        "update",
        "iterations",
        "build_points",
        "capacity",
        "min_samples",
        "selections",
    ),
)


def combine_passes(estimates: list) -> Any:
    """One image `Estimate` from independent pass images, weighted by inverse variance.

    Pass `p` gets weight `count_p / v_p`, `v_p` the image-wide mean per-sample variance of the
    pass (so a noisy training pass counts little). The weights depend on each pass's data only
    through an average over every pixel and channel, a bias of relative order 1 / pixels. The
    result's `standard_deviation` is `standard_error * sqrt(count)` with `count` the total
    sample count, so `standard_error` is that of the weighted mean.
    """
    from ..estimators import Estimate

    variances = jnp.stack([jnp.mean(e.standard_deviation**2) for e in estimates])
    counts = jnp.stack([jnp.mean(e.count) for e in estimates])
    tiny = jnp.finfo(variances.dtype).tiny
    weights = counts / jnp.maximum(variances, tiny)
    weights = jnp.where(jnp.all(variances > 0), weights, counts)  # a noiseless image: by count
    weights = weights / jnp.sum(weights)
    mean = sum(w * e.mean for w, e in zip(weights, estimates))
    error2 = sum(w**2 * e.standard_deviation**2 / e.count for w, e in zip(weights, estimates))
    count = sum(e.count for e in estimates)
    return Estimate(
        mean, jnp.sqrt(error2 * count), count, sum(e.num_samples for e in estimates),
        sum(e.num_invalid for e in estimates),
    )  # fmt: skip


class GuidedRender(NamedTuple):
    """What `render_guided` returns.

    Attributes:
        image: the `Estimate` per pixel (all passes, inverse-variance weighted), mean
            `(height, width, 3)`.
        guide: the last trained `Guide`.
        passes: per pass `(kind, samples_per_pixel, seconds)`, kind `"train"` or `"render"`.
        pass_images: the per-pass `Estimate`s (before weighting).
    """

    image: Any
    guide: Guide
    passes: list
    pass_images: list


def render_guided(
    scene: Scene,
    samples_per_pixel: int,
    *,
    key,
    max_depth: int = 8,
    rr: str | None = None,
    rr_depth: int | None = None,
    training_passes: int = 4,
    training_spp: int = 1,
    depth: int = 8,
    directional: Any = None,
    update: Callable | None = None,
    iterations: int = 4,
    selections: tuple[float, ...] = DEFAULT_SELECTIONS,
    min_samples: int = 32,
    points: Callable | None = None,
    samples_per_pass: int | None = None,
    chunk_pixels: int = 4096,
    guide: Guide | None = None,
    on_pass: Callable[[str, int, float], None] | None = None,
) -> GuidedRender:
    """Guided path-traced image of the scene's camera (NEE + MIS, learned directions).

    Each pixel value is the box-filtered pixel integral of radiance, as in `render_path`. The
    first `training_passes` passes of `training_spp` samples per pixel each record every
    shaded vertex (`GuideSamples`) and refit the guide after the pass (`fit_guide`: a
    kd-tree of `depth` levels, one `directional` density per leaf, warm-started); the first pass
    samples materials alone (unless `guide` is given). The remaining `samples_per_pixel -
    training_passes * training_spp` samples are rendered with the last guide (path
    regeneration, passes of `samples_per_pass`). Every pass is an unbiased image; they are
    merged by `combine_passes` (inverse-variance weights).

    Args:
        scene: the `Scene`, with a camera and lights.
        samples_per_pixel: total samples per pixel, training included.
        key: a typed key.
        max_depth: as in `render_path` (the `"path"` integrator).
        rr: as in `render_path`.
        rr_depth: as in `render_path`.
        training_passes: passes whose vertices train the guide (0: use `guide` as given).
        training_spp: samples per pixel of each training pass.
        depth: levels of the spatial tree (`2**depth` cells).
        directional: an unbatched directional density every leaf starts from (default
            `default_directional()`, 4 vMF lobes).
        update: `update(member, directions, values, pdfs) -> member` refitting one leaf
            (default: `iterations` EM steps; needed for a family `em_step` does not know).
        iterations: EM steps per training pass.
        selections: candidate probabilities of sampling the guide, chosen per cell.
        min_samples: non-zero samples a cell needs to be sampled at all.
        points: point-set function as in `render_path` (default `jaxmc.points.independent`).
            A point set with `start` (independent, Sobol', Halton) runs one sequence per pixel
            through the training passes and on into the rendering passes; others get a fresh
            design per pass.
        samples_per_pass: samples per pixel per rendering pass (default: the largest count
            of at most 64 that divides the samples left after training).
        chunk_pixels: as in `render_path`.
        guide: a trained `Guide` to start from (and, with `training_passes = 0`, to use).
        on_pass: called as `on_pass(kind, samples_per_pixel, seconds)` after each pass.
    """
    import time

    if scene.camera is None:
        raise ValueError("render_guided needs a scene with a camera.")
    if scene.emitters is None or scene.emitters.num_emitters == 0:
        raise ValueError("render_guided needs a scene with lights (it is the NEE path tracer).")
    rr, rr_depth = check_path_options("path", max_depth, rr, rr_depth)
    for name, value in (("training_passes", training_passes), ("training_spp", training_spp)):
        if not isinstance(value, int) or isinstance(value, bool) or value < 0:
            raise ValueError(f"{name} must be an int >= 0, got {value!r}.")
    if training_passes and training_spp < 1:
        raise ValueError("training_spp must be >= 1 when there are training passes.")
    if training_passes == 0 and guide is None:
        raise ValueError("with training_passes=0 pass a trained guide=.")
    remaining = samples_per_pixel - training_passes * training_spp
    if not isinstance(samples_per_pixel, int) or remaining < 0:
        raise ValueError(
            f"samples_per_pixel ({samples_per_pixel!r}) must be an int of at least "
            f"training_passes * training_spp = {training_passes * training_spp}."
        )
    _check_selections(selections)
    dtype = scene.camera.to_world.dtype
    if guide is None:
        guide = initial_guide(
            default_directional(dtype=dtype) if directional is None else directional, depth,
            dtype,
        )  # fmt: skip
    integrand = GuidedIntegrand(max_depth, rr, rr_depth)
    point_set, continues = resolve_points(points)
    passes, images = [], []
    key_stream, key_fit = jax.random.split(key)
    for index in range(training_passes):
        began = time.perf_counter()
        # Continuing sets: one stream per pixel (the pass starts where the last ended);
        # others: a fresh design per pass.
        pass_key = key_stream if continues else jax.random.fold_in(key_stream, index)
        estimate, samples = _training_pass(
            GuidedScene(scene, guide), pass_key, jnp.asarray(index * training_spp, jnp.uint32),
            integrand, training_spp, point_set, continues, dtype,
        )  # fmt: skip
        guide = _fit_guide(
            guide, samples, jax.random.fold_in(key_fit, index), update=update,
            iterations=iterations, min_samples=min_samples, selections=selections,
        )  # fmt: skip
        jax.block_until_ready((estimate, guide))
        seconds = time.perf_counter() - began
        passes.append(("train", training_spp, seconds))
        images.append(estimate)
        if on_pass is not None:
            on_pass("train", training_spp, seconds)
    if remaining:
        if samples_per_pass is None:  # the largest pass of at most 64 that divides the rest
            samples_per_pass = max(
                d for d in range(1, min(remaining, 64) + 1) if remaining % d == 0
            )
        began = time.perf_counter()
        estimate = render_passes(
            GuidedScene(scene, guide), integrand, remaining,
            key=key_stream if continues else jax.random.fold_in(key_stream, training_passes),
            points=points, samples_per_pass=samples_per_pass, chunk_pixels=chunk_pixels,
            name="render_guided", first_sample=training_passes * training_spp if continues else 0,
        )  # fmt: skip
        jax.block_until_ready(estimate)
        seconds = time.perf_counter() - began
        passes.append(("render", remaining, seconds))
        images.append(estimate)
        if on_pass is not None:
            on_pass("render", remaining, seconds)
    return GuidedRender(combine_passes(images), guide, passes, images)
