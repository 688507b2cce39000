"""The package's version, in a bottom-layer module so that :mod:`contourdtm.io` reads it without
importing the package (and so the pipeline) above it."""
__version__ = "0.1.0"
