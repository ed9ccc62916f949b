"""`python -m perception`: run the inference service."""

import sys

from perception.service import main

sys.exit(main())
