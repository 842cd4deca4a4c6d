"""Facts the docs state that the code decides, and the site's navigation, checked without a
full `mkdocs build` (tests/test_docs.py runs that)."""

import pathlib
import re

import yaml

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _nav_entries(node, out):
    if isinstance(node, list):
        for item in node:
            _nav_entries(item, out)
    elif isinstance(node, dict):
        for title, value in node.items():
            if isinstance(value, str):
                out.append((title, value))
            else:
                _nav_entries(value, out)
    return out


def _mkdocs_config():
    # mkdocs.yml has no custom tags, so the safe loader reads it.
    return yaml.safe_load((ROOT / "mkdocs.yml").read_text())


def test_nav_titles_and_pages_are_unique():
    entries = _nav_entries(_mkdocs_config()["nav"], [])
    titles = [title for title, _ in entries]
    pages = [page for _, page in entries]
    assert len(set(titles)) == len(titles), sorted(t for t in titles if titles.count(t) > 1)
    assert len(set(pages)) == len(pages), sorted(p for p in pages if pages.count(p) > 1)


def test_estimators_page_states_the_real_default_chunk_and_no_missing_design_doc():
    from jaxmc import _integrate

    text = (ROOT / "docs" / "estimators.md").read_text()
    exponent = _integrate.DEFAULT_CHUNK_SIZE.bit_length() - 1
    assert 2**exponent == _integrate.DEFAULT_CHUNK_SIZE
    stated = set(re.findall(r"2\^(\d+) in `jaxmc/_integrate.py`", text))
    assert stated == {str(exponent)}, stated
    assert "DESIGN.md" not in text and not (ROOT / "DESIGN.md").exists()


def test_api_pages_document_public_paths_only():
    for page in (ROOT / "docs" / "api").glob("*.md"):
        private = re.findall(r"^::: (jaxmc\._\S+)", page.read_text(), re.M)
        assert not private, f"{page.name} documents private paths {private}"


def test_griffe_extension_exposes_lazy_names_under_jaxmc():
    import griffe

    spec = _mkdocs_config()["plugins"][1]["mkdocstrings"]["handlers"]["python"]["options"]
    assert "docs/griffe_lazy_names.py:LazyNames" in spec["extensions"]
    extensions = griffe.load_extensions(str(ROOT / "docs/griffe_lazy_names.py") + ":LazyNames")
    package = griffe.load("jaxmc", search_paths=[str(ROOT)], extensions=extensions)
    for name in ("integrate", "enable_compilation_cache", "Estimate", "combine"):
        member = package[name]
        assert member.path == f"jaxmc.{name}"
        assert member.target.docstring is not None, name  # resolves to the real object
    assert package["integrate"].target.path == "jaxmc._integrate.integrate"
