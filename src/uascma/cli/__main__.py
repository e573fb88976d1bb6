"""``python -m uascma.cli`` runs the command line."""

import sys

from uascma.cli.main import main

sys.exit(main())
