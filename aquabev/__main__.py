import sys

from aquabev.cli import main

sys.exit(main())
