"""Reproduce the paper's Section 4 on MuJoCo: docs/reproduction.md and docs/figures/*.png.

Usage: python scripts/reproduce_paper.py [--out docs]   (the same as `fjmj reproduce`)
"""

import sys

from fjmj.cli import main

if __name__ == "__main__":
    sys.exit(main(["reproduce", *sys.argv[1:]]))
