"""Device meshes for `integrate` and the renderers: one global stream, split by index ranges.

The random stream of an estimate is a pure function of (key, sample index) (counter-based
hashes, Sobol' start indices, per-pixel `fold_in`), so a device can compute any contiguous part
of it without talking to the others. A run on a mesh gives each device its own index range (or
its own pixels), and only the small per-device `Estimate`s travel: they are all-gathered and
merged with `combine` in device order, so every device (and every process of a multi-host run)
holds the same replicated result, equal to the one-device result up to floating-point
reassociation of the sums.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, PartitionSpec

MESH_AXIS = "devices"
Array = jax.Array


def resolve_mesh(mesh: Any) -> Mesh | None:
    """The `Mesh` named by a `mesh=` argument, or None for a single-device run.

    Accepts None (no sharding), `"all"` (every device of every process: `jax.devices()`, which
    on one host is every local device), `"local"` (this process's devices only), a sequence of
    `jax.Device`, or a `jax.sharding.Mesh` of any shape (all its axes are used together, in
    row-major device order).
    """
    if mesh is None:
        return None
    if isinstance(mesh, Mesh):
        return mesh
    if isinstance(mesh, str):
        if mesh == "all":
            devices = jax.devices()
        elif mesh == "local":
            if jax.process_count() > 1:
                raise ValueError(
                    'mesh="local" in a multi-process run would compute the same estimate in '
                    'every process from that process\'s devices; use mesh="all"'
                )
            devices = jax.local_devices()
        else:
            raise ValueError(f'mesh must be None, "all", "local", devices or a Mesh, got {mesh!r}')
        return Mesh(np.array(devices), (MESH_AXIS,))
    if (
        isinstance(mesh, Sequence)
        and len(mesh) > 0
        and all(isinstance(device, jax.Device) for device in mesh)
    ):
        if len(set(mesh)) != len(mesh):
            raise ValueError("mesh devices must be distinct")
        return Mesh(np.array(list(mesh)), (MESH_AXIS,))
    raise TypeError(
        'mesh must be None, "all", "local", a sequence of jax devices or a jax.sharding.Mesh, '
        f"got {type(mesh).__name__}"
    )


def axes(mesh: Mesh) -> tuple[str, ...]:
    """All axis names of the mesh: the work is split over their product."""
    return tuple(mesh.axis_names)


def device_map(function: Callable[[Array], Any], mesh: Mesh, *arguments: Any) -> Any:
    """Run `function(device_index, *arguments)` once per mesh device; its output must be
    replicated (the same on every device), which `gather` makes of per-device values."""
    spec = PartitionSpec(axes(mesh))
    indices = jnp.arange(mesh.size, dtype=jnp.uint32)

    def body(index, *rest):
        return function(index[0], *rest)

    # check_vma=False: the streams' loop carries start replicated (zeros) and become
    # per-device after one step, which the varying-axes checker would reject.
    return jax.shard_map(
        body,
        mesh=mesh,
        in_specs=(spec,) + (PartitionSpec(),) * len(arguments),
        out_specs=PartitionSpec(),
        check_vma=False,
    )(indices, *arguments)


def gather(tree: Any, mesh: Mesh) -> Any:
    """Inside `device_map`: every device's value, stacked on a new leading axis (device order)."""
    return jax.tree.map(lambda leaf: jax.lax.all_gather(leaf, axes(mesh)), tree)


def all_true(flag: Array, mesh: Mesh) -> Array:
    """Inside `device_map`: whether `flag` holds on every device (the same answer on each)."""
    return jax.lax.psum(jnp.where(flag, 0, 1).astype(jnp.int32), axes(mesh)) == 0


def _pad_rows(tree: Any, rows: int, padded: int) -> Any:
    """Pads every leaf's leading axis from `rows` to `padded` by repeating the last row."""
    if padded == rows:
        return tree
    return jax.tree.map(
        lambda leaf: jnp.concatenate(
            [leaf, jnp.broadcast_to(leaf[-1:], (padded - rows,) + leaf.shape[1:])]
        ),
        tree,
    )


def _even_map(function: Callable, inputs: Any, batch_size: int, batched: bool = False) -> Any:
    """`lax.map` in equal batches of at most `batch_size` rows.

    `lax.map` with a remainder compiles the body twice (the scanned batches and the remainder);
    for a renderer's per-pixel program that doubled compile time. Here the rows are padded to
    `batches * ceil(rows / batches)` (fewer than `batches` extra rows, dropped afterwards).
    With `batched`, `function` maps a whole batch of rows to a batch of results itself.
    """
    rows = jax.tree.leaves(inputs)[0].shape[0]
    batches = -(-rows // batch_size)
    size = -(-rows // batches)
    padded = _pad_rows(inputs, rows, batches * size)
    if batched:
        split = jax.tree.map(lambda leaf: leaf.reshape((batches, size) + leaf.shape[1:]), padded)
        out = jax.lax.map(function, split)
        out = jax.tree.map(lambda leaf: leaf.reshape((batches * size,) + leaf.shape[2:]), out)
    else:
        out = jax.lax.map(function, padded, batch_size=size)
    return jax.tree.map(lambda leaf: leaf[:rows], out)


def map_pixels(
    function: Callable, inputs: Any, mesh: Mesh | None, batch_size: int, *, batched: bool = False
) -> Any:
    """`lax.map(function, inputs, batch_size=...)`, with the leading axis split across `mesh`.

    Each device maps its contiguous block of rows (the rows are padded to a multiple of the
    device count by repeating the last one, and the padding dropped); the results are gathered,
    so the output is replicated on every device. A row's arithmetic does not depend on the
    split; its last bits may, since XLA compiles each block shape on its own. With `batched`,
    `function` takes a batch of at most `batch_size` rows and returns a batch of results.
    """
    if mesh is None:
        return _even_map(function, inputs, batch_size, batched)
    rows = jax.tree.leaves(inputs)[0].shape[0]
    per_device = -(-rows // mesh.size)

    def body(block):
        out = _even_map(function, block, batch_size, batched)
        return jax.tree.map(lambda leaf: jax.lax.all_gather(leaf, axes(mesh), tiled=True), out)

    out = jax.shard_map(
        body, mesh=mesh, in_specs=(PartitionSpec(axes(mesh)),), out_specs=PartitionSpec(),
        check_vma=False,
    )(_pad_rows(inputs, rows, per_device * mesh.size))  # fmt: skip
    return jax.tree.map(lambda leaf: leaf[:rows], out)
