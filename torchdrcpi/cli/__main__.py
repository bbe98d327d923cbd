"""``python -m torchdrcpi.cli``: the command line, as the ``torchdrcpi`` script."""

import sys

from torchdrcpi.cli import main

sys.exit(main())
