"""``python -m sqp_tube``: the ``sqp-tube`` command line (:mod:`sqp_tube.cli`)."""

from sqp_tube.cli import main

raise SystemExit(main())
