"""``python -m mixer`` is ``sls calibrate``."""

import sys

from mixer.calibrate_cli import main

sys.exit(main(sys.argv[1:]))
