"""levtune's version (one place: the package, the CLI and the headers read it)."""

__version__ = "0.1.0"
