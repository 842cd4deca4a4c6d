"""The documentation site builds in strict mode, every public name has a docstring, and the
getting-started and theory pages' code runs."""

import html
import importlib
import inspect
import os
import pathlib
import subprocess
import sys

import jaxmc

ROOT = pathlib.Path(__file__).resolve().parents[1]
# Facade modules, each with `__all__` and a page docs/api/<name>.md of its own.
MODULES = ("points", "warp", "distributions", "estimators", "quadrature", "render", "report",
           "testing", "learn")  # fmt: skip


def _public(module):
    """(name, object) for every name in `module.__all__`."""
    assert hasattr(module, "__all__"), f"{module.__name__} has no __all__"
    return [(name, getattr(module, name)) for name in module.__all__]


def _documented(value) -> bool:
    """Whether `value` (a function, class or other callable) has a docstring of its own.

    Dataclasses, and so `equinox.Module`s, without a docstring get `__doc__` set to their
    signature, `Name(field, ...)`; that does not count."""
    doc = value.__doc__ if isinstance(value, type) else inspect.getdoc(value)
    if not doc or not doc.strip():
        return False
    name = getattr(value, "__name__", "")
    return not (isinstance(value, type) and doc.startswith(f"{name}(") and "\n" not in doc)


def test_every_public_name_has_a_docstring():
    """Every module, class, function and other callable exported by jaxmc's public modules has
    its own docstring. Plain constants (tuples, dicts, ints) are skipped: Python gives them no
    `__doc__`; the API pages show those that have an attribute docstring in the source."""
    modules = [jaxmc] + [importlib.import_module(f"jaxmc.{name}") for name in MODULES]
    modules.append(jaxmc.testing.integrands)
    missing = []
    for module in modules:
        assert (module.__doc__ or "").strip(), module.__name__
        for name, value in _public(module):
            if inspect.ismodule(value):
                documented = bool((value.__doc__ or "").strip())
            elif inspect.isfunction(value) or inspect.isclass(value) or callable(value):
                documented = _documented(value)
            else:
                continue
            if not documented:
                missing.append(f"{module.__name__}.{name}")
    assert not missing, f"public names without a docstring: {missing}"


def test_mkdocs_build_strict(tmp_path):
    """`mkdocs build --strict` succeeds (a griffe warning about a docstring, a broken link or a
    missing figure fails it), and the API pages hold the docstrings of every public callable."""
    site = tmp_path / "site"
    completed = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},
    )
    assert completed.returncode == 0, (completed.stdout + completed.stderr)[-6000:]

    top = (site / "api" / "jaxmc" / "index.html").read_text()
    first_line = inspect.getdoc(jaxmc.integrate).splitlines()[0]
    assert html.escape(first_line.split("`")[0], quote=False) in top, first_line
    for name in MODULES:
        page = (site / "api" / name / "index.html").read_text()
        module = importlib.import_module(f"jaxmc.{name}")
        for member, value in _public(module):
            anchor = f"jaxmc.{name}.{member}"
            if inspect.ismodule(value) or not callable(value):
                continue
            assert f'id="{anchor}"' in page, f"{anchor} is missing from docs/api/{name}.md"
    for page in ("getting_started", "theory/quadrature", "theory/path_tracing"):
        assert (site / page / "index.html").exists(), page


# Runs every ```python block of the given pages, each in a fresh namespace, in one process with
# JAX's default configuration (not the suite's strict promotion), resetting x64 between blocks
# because a block may enable it.
_SNIPPET_RUNNER = r"""
import pathlib, re, sys, traceback
import jax
import jaxmc  # before any computation, as the pages say
failed = 0
for name in sys.argv[1:]:
    blocks = re.findall(r"```python\n(.*?)```", pathlib.Path(name).read_text(), re.S)
    for index, block in enumerate(blocks):
        jax.config.update("jax_enable_x64", False)
        try:
            exec(compile(block, f"{name}[{index}]", "exec"), {"__name__": "__snippet__"})
            print(f"SNIPPET ok {name}[{index}]", flush=True)
        except Exception:
            failed += 1
            print(f"SNIPPET FAILED {name}[{index}]\n{traceback.format_exc()}", flush=True)
sys.exit(1 if failed else 0)
"""


def test_getting_started_and_theory_code_runs():
    """The code on the getting-started and theory pages runs as a user would paste it."""
    pages = [ROOT / "docs" / "getting_started.md", *sorted((ROOT / "docs" / "theory").glob("*.md"))]
    expected = sum(page.read_text().count("```python\n") for page in pages)
    assert expected >= len(pages)  # every page has runnable code
    completed = subprocess.run(
        [sys.executable, "-c", _SNIPPET_RUNNER, *map(str, pages)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "MPLBACKEND": "Agg"},
    )
    report = completed.stdout[-8000:] + completed.stderr[-3000:]
    assert completed.returncode == 0, report
    assert completed.stdout.count("SNIPPET ok ") == expected, report
