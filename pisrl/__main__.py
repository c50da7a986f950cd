"""``python -m pisrl``: the figures pipeline's command line (:mod:`pisrl.experiments.cli`).

Imports: :mod:`pisrl.experiments.cli` only.
"""

import sys

from pisrl.experiments.cli import cli

sys.exit(cli())
