"""``python -m reverb_twin``: the ``reverb-twin`` command line."""

from reverb_twin.cli import main

raise SystemExit(main())
