"""``python -m dsmotion.cli``: the ``dsmotion`` command line."""

import sys

from dsmotion.cli import main

sys.exit(main())
