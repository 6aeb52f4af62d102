"""``python -m service``: run the gRPC planning service (see service/server.py)."""

import sys

from .server import main

sys.exit(main())
