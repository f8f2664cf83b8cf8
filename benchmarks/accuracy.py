"""The validation protocol of Ren et al. 2011 (§8, Figs. 8 and 10): `pocketrefl validate`.

    python benchmarks/accuracy.py [--quick] [--parts main,ablations,...] [--out DIR] [--json FILE]

Writes DIR/validation.json (every figure), DIR/fig8.png and DIR/worst.png; see
docs/validation.md for the protocol and the meaning of each figure.
"""

from __future__ import annotations

import argparse

from pocketrefl.validate.protocol import PARTS, run_validation


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="the CI smoke version (minutes)")
    ap.add_argument("--parts", default=",".join(PARTS))
    ap.add_argument("--out", default="benchmarks/.cache/validation")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    run_validation(
        args.out,
        quick=args.quick,
        parts=[p for p in args.parts.split(",") if p],
        progress=False,
        json_path=args.json,
    )


if __name__ == "__main__":
    main()
