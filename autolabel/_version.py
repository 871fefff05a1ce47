"""The package version, read by pyproject.toml and `autolabel --version`."""

__version__ = "0.1.0"
