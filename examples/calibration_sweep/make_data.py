"""A tiny stand-in dataset for the sweep walk-through (replace it by your own: ``anyview data sim``).

Writes OUT/ with ``dataset.json`` and 11 episodes (6 train, 2 val, 3 test) of 8 frames at
64 x 64 from two cameras (``cam0`` and ``canonical``, each with its ``K`` and ``T_world_cam`` in
``episode.json``): a bright bar whose position encodes task progress. It is made in a second,
so the walk-through runs anywhere; its numbers show the sweep working, not a real model's
sensitivity (for that, sweep your own checkpoint on your own rig's data).

Usage: python make_data.py OUT
"""

from __future__ import annotations

import sys

from episodes.synthetic import synthetic_dataset

if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__.strip().splitlines()[-1])
    print(f"wrote a synthetic dataset to {synthetic_dataset(sys.argv[1])}")
