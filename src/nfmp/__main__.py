"""``python -m nfmp`` runs the command line."""

import sys

from nfmp.cli import main

sys.exit(main())
