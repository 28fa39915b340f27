"""`python -m gibake ...` with the bpy module installed."""

import sys

from .addon.cli import main

sys.exit(main())
