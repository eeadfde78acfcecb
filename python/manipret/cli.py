"""The ``manipret`` command line.

Exit codes: 0 success, 1 the work failed (bad file, failed computation), 2 bad usage.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

import numpy as np

from .errors import ManipretError

__all__ = ["main"]


def _cmd_demo(args: argparse.Namespace) -> int:
    from .skeleton import Skeleton

    print("manipret demo — what is built so far: the skeleton and FK core.")
    print(
        "(The full retargeting pipeline is not built yet; this demo says so instead of faking it.)"
    )
    for h in (1.55, 1.75, 1.95):
        sk = Skeleton.default(height=h)
        assert sk.rest_root is not None
        pos = sk.forward(sk.rest_rotations(), sk.rest_root)
        top = float(np.max(pos[:, 1]))
        span = float(np.ptp(pos[:, 0]))
        print(
            f"  default skeleton of {h:.2f} m: {len(sk)} joints, head top {top:.3f} m, arm span {span:.3f} m"
        )
    return 0


Command = Callable[[argparse.Namespace], int]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="manipret", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser("demo", help="run the demo on the bundled scenes")
    d.add_argument("--out", default="manipret-demo", help="output folder (default: %(default)s)")
    d.set_defaults(run=_cmd_demo)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code."""
    args = _parser().parse_args(argv)
    run: Command = args.run
    try:
        return run(args)
    except ManipretError as e:
        print(f"manipret {args.command}: error: {e}", file=sys.stderr)
        return 1
    except OSError as e:
        print(f"manipret {args.command}: error: {e}", file=sys.stderr)
        return 1
