"""``python -m hybridctl``: the command line (:mod:`hybridctl.cli`), for an environment whose scripts folder is
not on PATH."""

from .cli import main

raise SystemExit(main())
