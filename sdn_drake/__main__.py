"""``python -m sdn_drake``: the same as the ``sdn-drake`` command."""

import sys

from sdn_drake.cli import main

sys.exit(main())
