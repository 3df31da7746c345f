"""``python -m gea_agent.data``: the same as ``gea-collect``."""

import sys

from gea_agent.data.collect import main

sys.exit(main())
