"""``python -m sim_bridge`` is ``sls sim``."""

import sys

from sim_bridge.cli import main

sys.exit(main(sys.argv[1:]))
