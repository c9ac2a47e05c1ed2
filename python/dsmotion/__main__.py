"""``python -m dsmotion``: the ``dsmotion`` command line (:mod:`dsmotion.cli`)."""

import sys

from dsmotion.cli import main

if __name__ == "__main__":
    sys.exit(main())
