"""``python -m smoothid``: the command line, as the ``smoothid`` entry point (:func:`smoothid.cli.main`)."""

import sys

from smoothid.cli import main

sys.exit(main())
