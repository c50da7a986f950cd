"""``python -m pisrl``: the figures pipeline's command line (:mod:`pisrl.experiments.replicate`)."""

import sys

from pisrl.experiments.replicate import cli

sys.exit(cli())
