"""Entry point of the isolated reader's child process (``python -P -m dsqn_sdk.format._child``)."""

import sys

from .isolation import child_main

raise SystemExit(child_main(sys.argv[1:]))
