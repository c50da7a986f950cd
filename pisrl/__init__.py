"""pisrl: a reference replication of PI-SRL on the RL-Competition helicopter hovering task.

Importing the package registers the Gymnasium environment ``pisrl/HelicopterHover-v0``
(:class:`pisrl.sim.env.HelicopterHoverEnv`).
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("pisrl")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.1.0"

from pisrl.sim.env import ENV_ID, register

register()

__all__ = ["ENV_ID", "__version__"]
