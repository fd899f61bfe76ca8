"""graspkit: record, label and learn grasp-type probabilities. CLI and demo glue only."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("graspkit")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"
