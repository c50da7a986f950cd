"""pisrl: a reference replication of PI-SRL on the RL-Competition helicopter hovering task."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("pisrl")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.1.0"
