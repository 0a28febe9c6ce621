from __future__ import annotations

import sys

from fieldbci.cli import main

sys.exit(main())
