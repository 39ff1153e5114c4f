"""`python -m bwm.cli`."""

import sys

from bwm.cli import main

sys.exit(main())
