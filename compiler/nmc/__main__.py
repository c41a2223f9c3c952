"""``python -m nmc``: the same as the nmc command."""
import sys

from .cli import main

sys.exit(main())
