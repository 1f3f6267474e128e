"""`python -m legrepurpose.cli ...`: the `legrepurpose` command line."""

import sys

from . import main

sys.exit(main())
