"""Studies (named lists of methods) for ``etgl ablate``."""
