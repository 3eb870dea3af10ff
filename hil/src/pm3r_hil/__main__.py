"""`python -m pm3r_hil ...`: the same commands as the `pm3r-hil` console script."""

import sys

from pm3r_hil.cli.main import main

sys.exit(main())
