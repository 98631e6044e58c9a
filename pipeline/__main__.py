"""`python -m pipeline <verb>`: run, check, status, swap, stop, profile."""

import sys

from pipeline.cli import main

sys.exit(main())
