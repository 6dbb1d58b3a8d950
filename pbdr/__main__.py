"""`python -m pbdr ...` is the `pbdr` console script."""

import sys

from pbdr.cli import main

sys.exit(main())
