"""`python -m jaxmc ...`: see `python -m jaxmc --help`."""

import sys

from ._cli import main

sys.exit(main())
