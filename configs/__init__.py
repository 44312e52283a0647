"""The shipped generator configs (*.toml), installed as the package ``datagen.configs``
(pyproject.toml) so that `datagen.resources` finds them from a checkout and from a wheel."""
