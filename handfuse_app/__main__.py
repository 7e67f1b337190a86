import sys

from handfuse_app.cli import main

sys.exit(main())
