"""``python -m fleet``: the same as the ``fleet`` console script."""
import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
