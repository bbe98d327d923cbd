"""``python -m torchdrcpi``: the command line, as the ``torchdrcpi`` script."""

import sys

from torchdrcpi.cli import main

sys.exit(main())
