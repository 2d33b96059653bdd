"""``python -m wmr_formation_ros.cli``: the ``wmr-formation`` command."""

import sys

from wmr_formation_ros.cli import main

sys.exit(main())
