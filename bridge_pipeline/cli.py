"""The ``bridge-pipeline`` command line.

Each stage package that offers a command contributes a ``register(subparsers)``
function that adds its sub-command and sets ``func`` on the parser; this module
only assembles them, so the CLI never holds stage logic itself.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable, Sequence

# (module, attribute) of each sub-command's register function, imported lazily so
# that ``bridge-pipeline --help`` stays fast and one broken stage cannot hide the rest.
_COMMANDS: tuple[tuple[str, str], ...] = (
    ("bridge_pipeline.orchestration.commands", "register"),
    ("bridge_pipeline.orchestration.backfill", "register"),
    ("bridge_pipeline.synthetic.cli", "register"),
    ("bridge_pipeline.defects.cli", "register"),
)


def build_parser() -> argparse.ArgumentParser:
    import importlib

    parser = argparse.ArgumentParser(
        prog="bridge-pipeline",
        description="UAV bridge inspection pipeline: ingest flights, reconstruct, "
        "detect and map defects, export damage records.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for module_name, attr in _COMMANDS:
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name and (module_name + ".").startswith(exc.name + "."):
                continue  # that stage is not installed in this build

            raise
        register: Callable[[argparse._SubParsersAction], None] = getattr(module, attr)
        register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.WARNING,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    logging.getLogger("bridge_pipeline").setLevel(logging.DEBUG if args.verbose else logging.INFO)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except (ValueError, FileNotFoundError, RuntimeError) as exc:
        # Domain errors carry messages meant for the operator; no traceback.
        if args.verbose:
            raise
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
