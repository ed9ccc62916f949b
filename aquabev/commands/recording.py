"""Filled in below."""

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    pass
