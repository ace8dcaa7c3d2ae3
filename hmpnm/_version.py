"""hmpnm's version (one place; read by the package and by rendered inputs)."""

__version__ = "0.1.0"
