"""``python -m nmc``: the same as the nmc command."""
import sys

from .cli import main

if __name__ == "__main__":  # not in a worker process that multiprocessing spawns from here
    sys.exit(main())
