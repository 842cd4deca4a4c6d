"""Compile and run time of a diffuse-only scene vs the same scene forced to carry every kind.

Both scenes are Mitsuba's Cornell box (18 parallelograms, 3 Lambertian materials); the "all
kinds" scene also holds unused Phong, GGX, GGXConductor and Mirror materials, so its material
dispatch is a 5-way `lax.switch` (a select over all branches under `vmap`) while the diffuse one
calls the Lambertian code directly. The kernel: 2^18 camera rays -> closest hit -> BRDF value
for a direction built in the hit's frame. Timings are interleaved in one process and reported as
medians; compile time is `lower().compile()` of a fresh `jit` each repetition.

Usage: .venv/bin/python benchmarks/bench_scene_kinds.py [--log2-rays 18] [--repeats 5]
"""

import argparse
import statistics
import time

import jax
import jax.numpy as jnp

from jaxmc import render, warp
from jaxmc._render._materials import GGX, GGXConductor, Mirror, Phong


def shade(scene, u):
    """Closest hit and BRDF value for one camera ray; `u` (4,): pixel position and direction."""
    camera = scene.camera
    pixel_index = jnp.minimum((u[0] * camera.num_pixels).astype(jnp.int32), camera.num_pixels - 1)
    pixel = jnp.stack([pixel_index % camera.width, pixel_index // camera.width])
    origin, direction = render.camera_ray(camera, pixel, u[1:3])
    hit = render.closest_hit(scene, origin, direction)
    frame = warp.coordinate_system(hit.normal)
    wo = warp.to_local(frame, -direction)
    wo = wo * jnp.where(wo[2] < 0.0, -1.0, 1.0)  # two-sided shading for the benchmark
    wi = warp.square_to_cosine_hemisphere(jnp.stack([u[3], u[0]]))
    value = render.material_eval(scene, scene.material_of[hit.primitive], wo, wi)
    return jnp.where(hit.valid, value, 0.0)


def shade_only(scene, u):
    """BRDF value and sample of a random primitive's material (no ray): the dispatch alone."""
    primitive = jnp.minimum(
        (u[0] * scene.num_primitives).astype(jnp.int32), scene.num_primitives - 1
    )
    material = scene.material_of[primitive]
    wo = warp.square_to_cosine_hemisphere(u[1:3])
    wi = warp.square_to_cosine_hemisphere(jnp.stack([u[3], u[0]]))
    sample = render.material_sample(
        scene, material, wo, jnp.resize(u[1:], (scene.material_dimension,))
    )
    return render.material_eval(scene, material, wo, wi) + sample.weight


def kernel(scene, points):
    return jnp.mean(jax.vmap(shade, in_axes=(None, 0))(scene, points), axis=0)


def kernel_materials(scene, points):
    return jnp.mean(jax.vmap(shade_only, in_axes=(None, 0))(scene, points), axis=0)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--log2-rays", type=int, default=18)
    parser.add_argument("--repeats", type=int, default=5)
    arguments = parser.parse_args()
    diffuse = render.cornell_box()
    extra = [Phong(0.2, 0.3, 20.0), GGX(0.3, 0.9), GGXConductor(0.2, 0.2, 3.0), Mirror(0.9)]
    forced = render.cornell_box(extra_materials=extra)
    assert diffuse.num_materials == 3 and forced.num_materials == 7
    print(f"device: {jax.devices()[0]}; rays: 2^{arguments.log2_rays}")
    print(f"diffuse kinds: {[k.__name__ for k in diffuse.material_kinds]}")
    print(f"forced kinds:  {[k.__name__ for k in forced.material_kinds]}")

    points = jax.random.uniform(jax.random.key(0), (2**arguments.log2_rays, 4))
    scenes = {"diffuse": diffuse, "all kinds": forced}
    for title, function in [("closest hit + BRDF eval", kernel), ("BRDF eval + sample only",
                            kernel_materials)]:  # fmt: skip
        print(f"\n{title}:")
        measure(function, scenes, points, arguments)


def measure(function, scenes, points, arguments):
    compile_times = {name: [] for name in scenes}
    run_times = {name: [] for name in scenes}
    compiled = {}
    for _ in range(arguments.repeats):
        for name, scene in scenes.items():
            fresh = jax.jit(lambda s, p: function(s, p))
            start = time.perf_counter()
            compiled[name] = fresh.lower(scene, points).compile()
            compile_times[name].append(time.perf_counter() - start)
    results = {name: compiled[name](scene, points).block_until_ready() for name, scene in
               scenes.items()}  # fmt: skip
    difference = float(jnp.max(jnp.abs(results["diffuse"] - results["all kinds"])))
    for _ in range(arguments.repeats):
        for name, scene in scenes.items():
            start = time.perf_counter()
            compiled[name](scene, points).block_until_ready()
            run_times[name].append(time.perf_counter() - start)
    print(f"max |difference| of the two results: {difference:.3g}")
    print(f"{'scene':<10} {'compile s':>10} {'run s':>10} {'M/s':>10}")
    for name in scenes:
        compile_time = statistics.median(compile_times[name])
        run_time = statistics.median(run_times[name])
        rate = 2**arguments.log2_rays / run_time / 1e6
        print(f"{name:<10} {compile_time:>10.3f} {run_time:>10.4f} {rate:>10.2f}")
    compile_ratio = statistics.median(compile_times["all kinds"]) / statistics.median(
        compile_times["diffuse"]
    )
    run_ratio = statistics.median(run_times["all kinds"]) / statistics.median(run_times["diffuse"])
    print(f"ratio all kinds / diffuse: compile {compile_ratio:.2f}x, run {run_ratio:.2f}x")


if __name__ == "__main__":
    main()
