"""Private modules of `jaxmc.render`: geometry, scenes, materials, emitters, estimators."""
