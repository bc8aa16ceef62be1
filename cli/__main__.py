"""``python -m pacp_cli``: the same as the ``pacp`` command."""

import sys

from .main import main

sys.exit(main())
