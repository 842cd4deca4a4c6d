site_name: jaxmc
site_description: Monte Carlo estimation in JAX, with error bars.
docs_dir: docs
# `tests/test_docs.py` builds this site with `mkdocs build --strict`; build it yourself with
# `pip install -e ".[docs]"` and `python -m mkdocs build --strict` (or `mkdocs serve`).

theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy
    - search.suggest

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            # jaxmc's lazily imported top-level names (`jaxmc.integrate`, ...) under their
            # public paths, so the inventory and cross-references use `jaxmc.integrate`.
            extensions:
              - docs/griffe_lazy_names.py:LazyNames
            docstring_style: google
            docstring_options:
              # Shapes, dtypes and measures are given in the prose of each entry; many
              # parameters carry no annotation, and griffe would warn about every one.
              warn_missing_types: false
            members_order: source
            show_source: false
            show_signature_annotations: true
            separate_signature: true
            merge_init_into_class: true
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            heading_level: 2

not_in_nav: |
  /figures/*.md

# The griffe extension above is build code, not a page or asset of the site.
exclude_docs: |
  *.py

nav:
  - Home: index.md
  - Getting started: getting_started.md
  - Theory:
      - Quadrature against Monte Carlo: theory/quadrature.md
      - QMC and randomised QMC: theory/qmc.md
      - Random variables and the inverse-CDF transform: theory/random_variables.md
      - The primary and the secondary estimator: theory/estimators.md
      - Importance sampling: theory/importance_sampling.md
      - Irradiance estimators: theory/irradiance.md
      - Direct illumination and MIS: theory/direct_illumination.md
      - Distribution ray tracing: theory/distribution_ray_tracing.md
      - Path tracing and Russian roulette: theory/path_tracing.md
      - Learning importance distributions: theory/learning.md
      - Error against run time: theory/error_vs_time.md
      - Numerical stability: theory/stability.md
  - Guides:
      - Point sets: points.md
      - Warps and distributions: warps_and_distributions.md
      - Estimators and integrate: estimators.md
      - Quadrature: quadrature.md
      - The curse of dimensionality: curse_of_dimensionality.md
      - Convergence reports (jaxmc.report): report.md
      - Testing your samplers: testing.md
      - Genz test integrands: integrands.md
      - "Numerical stability: the stiff and extreme battery": stability.md
      - Bad input: bad_input.md
      - "Rendering: shapes, scenes, camera, images": render_scenes.md
      - "Rendering: materials": render_materials.md
      - "Rendering: emitters and irradiance": render_irradiance.md
      - "Rendering: direct illumination and MIS": render_direct.md
      - "Rendering: path tracing": render_path.md
      - "Rendering: how the core fits together": render_architecture.md
      - "Rendering: path guiding": guide.md
      - Learning importance distributions (jaxmc.learn): learn.md
      - Scale-out: scale.md
  - API reference:
      - jaxmc: api/jaxmc.md
      - jaxmc.points: api/points.md
      - jaxmc.warp: api/warp.md
      - jaxmc.distributions: api/distributions.md
      - jaxmc.estimators: api/estimators.md
      - jaxmc.quadrature: api/quadrature.md
      - jaxmc.render: api/render.md
      - jaxmc.report: api/report.md
      - jaxmc.testing: api/testing.md
      - jaxmc.learn: api/learn.md
  - Benchmarks: benchmarks.md
