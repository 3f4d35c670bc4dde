"""evofleet: the command line and the local-fleet launcher."""

__all__ = ["__version__"]
__version__ = "0.1.0"
