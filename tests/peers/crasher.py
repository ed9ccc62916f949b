"""Exits with status 3 at once: a child that keeps crashing."""

import sys

sys.exit(3)
