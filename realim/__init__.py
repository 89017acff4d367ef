"""realim: toolkit, simulator (Sim-IM) and benchmark for the Real-IM indoor human-motion dataset."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("realim")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
