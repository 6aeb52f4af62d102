"""``python -m finemotion`` is the ``finemotion`` command."""

import sys

from finemotion.cli.main import main

sys.exit(main())
