"""Griffe extension: document `jaxmc`'s lazily imported names under their public paths.

`jaxmc/__init__.py` imports nothing eagerly (`import jaxmc` stays cheap); `integrate`,
`enable_compilation_cache`, `Estimate` and `combine` are looked up in its `_NAMES` table by a
module `__getattr__`, which griffe's static analysis cannot follow. Without this extension the
API page had to document `jaxmc._integrate.integrate`, so the inventory (`objects.inv`) and
the page's anchors carried the private path and cross-references to `jaxmc.integrate` did not
resolve. Here every `_NAMES` entry becomes an alias member of the `jaxmc` package, as an
explicit `from ._integrate import integrate` would make it, so `::: jaxmc.integrate` renders
with the anchor and inventory name `jaxmc.integrate`. Registered in mkdocs.yml.
"""

from __future__ import annotations

import ast

import griffe


class LazyNames(griffe.Extension):
    """Adds `jaxmc._NAMES` (name -> (relative module, attribute)) as aliases of `jaxmc`."""

    def on_package(self, *, pkg: griffe.Module, **kwargs) -> None:
        if pkg.path != "jaxmc":
            return
        if "_NAMES" not in pkg.members:
            # A silent no-op would bring the private paths back unnoticed.
            raise RuntimeError("jaxmc/__init__.py has no _NAMES table for griffe_lazy_names")
        table = ast.literal_eval(str(pkg.members["_NAMES"].value))
        for name, (module, attribute) in table.items():
            if not module.startswith("."):
                raise RuntimeError(f"_NAMES[{name!r}] = {module!r}: expected a relative module")
            target = f"jaxmc{module}.{attribute}"
            pkg.set_member(name, griffe.Alias(name, target, parent=pkg))
