"""``python -m app`` runs the CLI."""

import sys

from app.entry import main

sys.exit(main())
