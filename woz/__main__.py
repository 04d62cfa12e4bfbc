"""``python -m woz`` is the ``gazewoz`` command."""

import sys

from woz.cli import main

sys.exit(main())
