"""``python -m mmfp.cli``: the same as the ``mmfp`` command."""

import sys

from mmfp.cli import main

sys.exit(main())
