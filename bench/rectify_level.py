"""A dataset of a tilted camera, resampled onto a level virtual camera: now `aquabev dataset rectify SRC DST`
(aquabev/commands/dataset.py; the resample is perception/camera_fit.py's, the one the perception service
applies to a tilted camera's frames for a level-contract model). Kept so the runs of docs/perception.md
("aquabev-v2") can be repeated as they were written:

    PYTHONPATH=. python bench/rectify_level.py SRC DST
"""

from __future__ import annotations

import sys

if __name__ == "__main__":
    from aquabev.cli import main

    sys.exit(main(["dataset", "rectify", *sys.argv[1:]]))
