"""Regenerates the embedded synthetic dataset in data/synthetic/ (see musdisc.datasets.synthetic).

python data/make_synthetic.py
"""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "python"))

from musdisc.datasets.synthetic import write  # noqa: E402

if __name__ == "__main__":
    print(write(HERE / "synthetic"))
