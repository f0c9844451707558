"""``python -m runbot_hw.cli``: the same as the ``runbot`` command."""

import sys

from runbot_hw.cli import main

sys.exit(main())
