"""bearingsim physics and dataset generation: a 4-DOF shaft + pedestal model of a deep-groove
ball bearing with localized (and compound) defects."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("bearingsim")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"
