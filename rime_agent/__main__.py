"""``python -m rime_agent`` is ``rime-train``."""

import sys

from rime_agent.cli import main

sys.exit(main())
