"""HISAR: constrained Cartesian control of a 7-axis laparoscope robot (Funda et al., 1995)."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("hisar-teleop")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"
