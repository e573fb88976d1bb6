"""``python -m uascma.cli`` runs the command line."""

import sys

from uascma.cli.app import main

sys.exit(main())
