"""``python -m reverb_twin``: the ``reverb-twin`` command line."""

from reverb_twin.cli import main

# Guarded, so that importing the module (Sphinx's autosummary imports every module) runs nothing.
if __name__ == "__main__":
    raise SystemExit(main())
