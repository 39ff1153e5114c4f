"""`python -m bwm` runs the command-line tool (also used under torchrun)."""

import sys

from bwm.cli import main

sys.exit(main())
