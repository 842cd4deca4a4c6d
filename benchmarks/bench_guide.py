"""Guided path tracing against jaxmc's unguided NEE + MIS path tracer and Mitsuba 3 (LLVM).

Two scenes at `--size`² (box filter, max_depth 8, Russian roulette from depth 5):

- `indirect`: `cornell_box(light_gap=0.1)`, the light turned to face the ceiling (the room is
  lit through the gap by the ceiling's reflection); jaxmc samples the light's spherical
  rectangle there (`--rectangle-sampling`, default spherical; Mitsuba samples its area). Reference: Mitsuba's 24 576-spp image in
  tests/data/cornell_indirect_mitsuba_128.npy.
- `plain`: `cornell_box()`. Reference: the team's 8192-spp Mitsuba image (`--plain-reference`,
  default ../shared/data/cornell_box_ref.npy, 256², block-averaged to `--size`).

For every method and sample count it prints the warm wall time (the first call, compilation
included, separately), the MSE against the reference (less the reference's own per-pixel
variance) and MSE x seconds, the error at equal time (MSE falls as 1 / time for an unbiased
renderer, so the method with the smaller MSE x seconds wins at any equal time). The guided
renderer's time includes its training passes and refits. A summary gives, per scene, the
equal-time MSE ratio of unguided / guided and Mitsuba's best sampler / guided at the largest
sample count. Run it alone on the machine (helpers beside it inflate timings 2-4x).

    python benchmarks/bench_guide.py [--size 128] [--spp 32 64 128 256] [--no-mitsuba]
    python benchmarks/bench_guide.py --figure docs/figures/guide.png

Needs `pip install -e ".[bench]"` for Mitsuba (and `eval "$(../shared/tools/mitsuba-llvm-env)"`
for its LLVM variant); `--no-mitsuba` runs without it.
"""

import argparse
import json
import pathlib
import sys
import time

import jax
import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

from jaxmc import render  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parent.parent
DATA = ROOT / "tests" / "data"
DEFAULT_PLAIN_REFERENCE = ROOT.parent / "shared" / "data" / "cornell_box_ref.npy"
DEFAULT_JSON = ROOT / "benchmarks" / "results" / "guide.json"


def block_mean(image: np.ndarray, size: int) -> np.ndarray:
    """`image` `(H, H, 3)` averaged over square blocks to `(size, size, 3)` (a box-filtered
    image at the coarser resolution)."""
    factor = image.shape[0] // size
    if factor * size != image.shape[0]:
        raise ValueError(f"--size must divide the reference's {image.shape[0]} pixels.")
    return image.reshape(size, factor, size, factor, 3).mean(axis=(1, 3))


def references(size: int, plain_path: pathlib.Path) -> dict:
    """Per scene: (reference image `(size, size, 3)`, its per-pixel variance)."""
    meta = json.loads((DATA / "cornell_indirect_mitsuba.json").read_text())
    indirect = np.load(DATA / meta["image_128"]).astype(np.float64)
    refs = {"indirect": (block_mean(indirect, size),
                         meta["pixel_variance_of_reference"] * (size / 128) ** 2)}  # fmt: skip
    plain_meta = json.loads((DATA / "cornell_path_mitsuba.json").read_text())
    if plain_path.exists():
        plain = np.load(plain_path).astype(np.float64)[..., :3]
        variance = plain_meta["per_pixel_rmse_of_reference"] ** 2 * (size / 256) ** 2
        refs["plain"] = (block_mean(plain, size), variance)
    else:
        print(f"plain reference {plain_path} missing: the plain scene is skipped")
    return refs


def scene_of(name: str, size: int, rectangle_sampling: str = "area") -> render.Scene:
    """The benchmark scene `name` at `size`²; `rectangle_sampling` applies to the indirect one
    (the plain box's light is far from every surface: solid-angle sampling only costs there)."""
    if name == "indirect":
        return render.cornell_box(light_gap=0.1, width=size, height=size,
                                  rectangle_sampling=rectangle_sampling)  # fmt: skip
    return render.cornell_box(width=size, height=size)


def mse(image, reference) -> float:
    image, (expected, variance) = np.asarray(image, np.float64), reference
    return float(np.mean((image - expected) ** 2) - variance)


def relative_mse(image, reference) -> float:
    """Mean of (image - reference)^2 / (reference^2 + 0.01) (the relMSE of the path-guiding
    literature, which weighs dark and bright regions alike), uncorrected for the reference's
    noise."""
    image, (expected, _) = np.asarray(image, np.float64), reference
    return float(np.mean((image - expected) ** 2 / (expected**2 + 0.01)))


GUIDED = dict(training_passes=4, training_spp=2, depth=6)
"""The guided renderer's options (`--training-passes`, `--training-spp`, `--depth`)."""


def guided_options(spp: int) -> dict:
    """The guided renderer's schedule at `spp`: `GUIDED` (a fixed training budget, the rest
    rendered with the last guide)."""
    return dict(GUIDED)


def run_jaxmc(scene, method: str, spp: int, seed: int):
    key = jax.random.key(seed)
    if method == "unguided":
        image = render.render_path(scene, spp, key=key)
        return image.mean, None
    result = render.render_guided(scene, spp, key=key, **guided_options(spp))
    return result.image.mean, result


def timed(function):
    start = time.perf_counter()
    value = jax.block_until_ready(function())
    return value, time.perf_counter() - start


def bench(args) -> dict:
    refs = references(args.size, pathlib.Path(args.plain_reference))
    rows = []
    mitsuba = None
    if not args.no_mitsuba:
        try:
            import _mitsuba

            variant = _mitsuba.load_variant(args.variant)
            mitsuba = (_mitsuba, variant)
        except ImportError as error:
            print(f"Mitsuba unavailable ({error}); its rows are skipped")
    images = {}
    for name, reference in refs.items():
        scene = scene_of(name, args.size, args.rectangle_sampling)
        for method in ("unguided", "guided"):
            for spp in args.spp:
                (_, _), first = timed(lambda: run_jaxmc(scene, method, spp, 1000))
                errors, relative, seconds = [], [], []
                for seed in range(args.seeds):
                    (image, result), elapsed = timed(lambda: run_jaxmc(scene, method, spp, seed))
                    errors.append(mse(image, reference))
                    relative.append(relative_mse(image, reference))
                    seconds.append(elapsed)
                row = dict(scene=name, method=method, spp=spp, first_call=first,
                           seconds=float(np.median(seconds)), mse=float(np.mean(errors)),
                           relmse=float(np.mean(relative)))  # fmt: skip
                if result is not None:
                    row["train_seconds"] = sum(t for k, _, t in result.passes if k == "train")
                    row["cells_guided"] = float(np.mean(np.asarray(result.guide.selection) > 0))
                    images[(name, "guide")] = result.guide
                rows.append(row)
                images[(name, method)] = np.asarray(image)
                print(_format(row), flush=True)
        if mitsuba is not None:
            module, variant = mitsuba
            for sampler in args.mitsuba_samplers:
                for spp in args.spp:
                    _, first, info = module.render_mitsuba(
                        scene, spp, seed=1000, sampler=sampler, variant=variant, details=True
                    )
                    errors, relative, seconds = [], [], []
                    for seed in range(args.seeds):
                        image, elapsed = module.render_mitsuba(
                            scene, spp, seed=seed, sampler=sampler, variant=variant
                        )
                        errors.append(mse(image, reference))
                        relative.append(relative_mse(image, reference))
                        seconds.append(elapsed)
                    row = dict(scene=name, method=f"mitsuba {sampler}", spp=spp,
                               first_call=first, seconds=float(np.median(seconds)),
                               mse=float(np.mean(errors)), relmse=float(np.mean(relative)),
                               variant=variant)  # fmt: skip
                    rows.append(row)
                    images[(name, f"mitsuba {sampler}")] = image
                    print(_format(row), flush=True)
        images[(name, "reference")] = reference[0]
    summary = _summary(rows, max(args.spp))
    for line in summary["lines"]:
        print(line)
    return {"rows": rows, "summary": summary, "images": images}


def _format(row: dict) -> str:
    extra = ""
    if "train_seconds" in row:
        extra = (
            f"  train {row['train_seconds']:.2f} s, {100 * row['cells_guided']:.0f}% cells guided"
        )
    head = f"{row['scene']:9s} {row['method']:22s} {row['spp']:5d} spp"
    times = f"first {row['first_call']:6.2f} s  run {row['seconds']:6.2f} s"
    errors = f"MSE {row['mse']:.3e}  MSE*s {row['mse'] * row['seconds']:.3e}"
    return f"{head}  {times}  {errors}  relMSE*s {row['relmse'] * row['seconds']:.3e}{extra}"


def _summary(rows: list, spp: int) -> dict:
    lines, ratios = [], {}
    for scene in sorted({row["scene"] for row in rows}):
        cost = {r["method"]: r["mse"] * r["seconds"] for r in rows
                if r["scene"] == scene and r["spp"] == spp}  # fmt: skip
        relcost = {r["method"]: r["relmse"] * r["seconds"] for r in rows
                   if r["scene"] == scene and r["spp"] == spp}  # fmt: skip
        if "guided" not in cost:
            continue
        ratios[scene] = {
            "unguided/guided": cost["unguided"] / cost["guided"],
            "relmse unguided/guided": relcost["unguided"] / relcost["guided"],
        }
        line = (f"{scene}: equal-time MSE unguided / guided = "
                f"{cost['unguided'] / cost['guided']:.2f}x (relMSE "
                f"{relcost['unguided'] / relcost['guided']:.2f}x) at {spp} spp")  # fmt: skip
        mits = {m: c for m, c in cost.items() if m.startswith("mitsuba")}
        if mits:
            best = min(mits, key=mits.get)
            ratios[scene]["mitsuba best/guided"] = mits[best] / cost["guided"]
            line += f"; Mitsuba's best ({best}) / guided = {mits[best] / cost['guided']:.2f}x"
            ratios[scene]["mitsuba best/guided relmse"] = (
                min(relcost[m] for m in mits) / relcost["guided"]
            )
            line += f" (relMSE {ratios[scene]['mitsuba best/guided relmse']:.2f}x)"
        lines.append(line)
    return {"lines": lines, "ratios": ratios}


def save_figure(result: dict, path: pathlib.Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows, images = result["rows"], result["images"]
    scenes = sorted({row["scene"] for row in rows})
    methods = ["unguided", "guided"] + sorted(
        {r["method"] for r in rows if "mitsuba" in r["method"]}
    )
    figure = plt.figure(figsize=(4 * (len(methods) + 1), 4 * (len(scenes) + 1)))
    grid = figure.add_gridspec(len(scenes) + 1, len(methods) + 1)
    for i, scene in enumerate(scenes):
        axis = figure.add_subplot(grid[i, 0])
        for method in methods:
            points = sorted((r["seconds"], r["mse"]) for r in rows
                            if r["scene"] == scene and r["method"] == method)  # fmt: skip
            if points:
                axis.loglog(*zip(*points), "o-", label=method)
        axis.set(title=f"{scene}: MSE against wall time", xlabel="seconds (training included)",
                 ylabel="MSE")  # fmt: skip
        axis.legend(fontsize=8)
        for j, method in enumerate(["reference"] + methods[:-1] if len(methods) > 2 else
                                   ["reference"] + methods):  # fmt: skip
            if (scene, method) not in images:
                continue
            axis = figure.add_subplot(grid[i, j + 1])
            axis.imshow(render.srgb_encode(np.clip(images[(scene, method)], 0, None)) if hasattr(
                render, "srgb_encode") else np.clip(images[(scene, method)], 0, 1))  # fmt: skip
            axis.set(title=f"{scene}: {method}", xticks=[], yticks=[])
    # The learned directional densities at three points of the indirect scene (lat-long maps,
    # world +y up).
    guide = images.get(("indirect", "guide"))
    if guide is not None:
        import jax.numpy as jnp

        theta = np.linspace(0, np.pi, 90)
        phi = np.linspace(-np.pi, np.pi, 180)
        t, p = np.meshgrid(theta, phi, indexing="ij")
        directions = np.stack([np.sin(t) * np.cos(p), np.cos(t), np.sin(t) * np.sin(p)], -1)
        spots = {"floor": ((-0.3, -0.999, 0.5), (0, 1, 0)),
                 "back wall": ((0.0, 0.3, -0.999), (0, 0, 1)),
                 "ceiling": ((0.5, 0.999, 0.3), (0, -1, 0))}  # fmt: skip
        for j, (label, (point, normal)) in enumerate(spots.items()):
            member, alpha = guide.sampler_at(
                jnp.asarray(point, jnp.float32), jnp.asarray(normal, jnp.float32)
            )
            density = jax.vmap(member.pdf)(jnp.asarray(directions.reshape(-1, 3), jnp.float32))
            axis = figure.add_subplot(grid[len(scenes), j])
            axis.imshow(np.asarray(density).reshape(t.shape), extent=(-180, 180, 180, 0),
                        aspect="auto", cmap="magma")  # fmt: skip
            axis.set(title=f"guide at the {label} {point}, alpha={float(alpha):.1f}",
                     xlabel="azimuth (deg)", ylabel="polar angle from +y (deg)")  # fmt: skip
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=80)
    print(f"figure: {path.resolve()}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--size", type=int, default=128)
    parser.add_argument("--spp", type=int, nargs="+", default=[32, 64, 128, 256])
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--no-mitsuba", action="store_true")
    parser.add_argument("--variant", default="llvm_ad_rgb")
    parser.add_argument("--mitsuba-samplers", nargs="+", default=["independent", "multijitter"])
    parser.add_argument("--plain-reference", default=str(DEFAULT_PLAIN_REFERENCE))
    parser.add_argument("--json", default=str(DEFAULT_JSON))
    parser.add_argument("--figure", default=None)
    parser.add_argument("--training-passes", type=int, default=GUIDED["training_passes"])
    parser.add_argument("--training-spp", type=int, default=GUIDED["training_spp"])
    parser.add_argument("--depth", type=int, default=GUIDED["depth"])
    parser.add_argument("--rectangle-sampling", choices=["area", "spherical"], default="spherical",
                        help="jaxmc's light sampling on the indirect scene (Mitsuba: area)")
    args = parser.parse_args()
    GUIDED.update(training_passes=args.training_passes, training_spp=args.training_spp,
                  depth=args.depth)  # fmt: skip
    result = bench(args)
    path = pathlib.Path(args.json)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"rows": result["rows"], "summary": result["summary"],
                                "args": vars(args)}, indent=1))  # fmt: skip
    print(f"json: {path.resolve()}")
    if args.figure:
        save_figure(result, pathlib.Path(args.figure))


if __name__ == "__main__":
    main()
