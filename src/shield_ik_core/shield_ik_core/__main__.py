"""Run the command-line tool: ``python -m shield_ik_core``."""

import sys

from .cli import main

sys.exit(main())
