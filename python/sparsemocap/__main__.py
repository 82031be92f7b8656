"""``python -m sparsemocap`` runs the command line."""

import sys

from .cli import main

# Guarded so that importing the module (Sphinx's autosummary imports every
# submodule) does not run the command line.
if __name__ == "__main__":
    sys.exit(main())
