"""``python -m finemotion.service``: run the gRPC planning service (see finemotion/service/server.py)."""

import sys

from .server import main

sys.exit(main())
