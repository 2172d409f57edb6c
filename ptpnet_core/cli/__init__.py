"""``ptpnet``: one entry point with a verb for each job.

Each verb lives in its own module ``ptpnet_core.cli.<verb>`` exposing ``add_parser(subparsers)``,
which registers the verb and sets ``func``. Verb modules import their heavy dependencies inside
``func`` so that ``ptpnet --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from ptpnet_core.errors import PtpnetError

VERB_MODULES = ("shoes", "render", "capture", "plan", "dataset", "train", "eval", "judge",
                "experiments", "bench", "cell", "pick", "demo")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ptpnet",
        description="Pixels to Plans: shoes, rendering, the RRT expert, datasets, training, "
                    "evaluation, experiments, benchmarks and the simulated cell.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="VERB")
    for name in VERB_MODULES:
        try:
            module = importlib.import_module(f"ptpnet_core.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"ptpnet_core.cli.{name}":
                raise
            continue
        module.add_parser(sub)
    return parser


def describe_os_error(exc: OSError) -> str:
    """``exc`` as ``what: 'path'`` (``FileExistsError(17, 'File exists', 'out')`` →
    ``File exists: 'out'``), naming both paths of a failed rename or link; an ``OSError``
    raised with a message of its own is that message."""
    if not exc.strerror:
        return str(exc) or type(exc).__name__
    text = exc.strerror
    if exc.filename is not None:
        text += f": {str(exc.filename)!r}"
    if exc.filename2 is not None:
        text += f" -> {str(exc.filename2)!r}"
    return text


def main(argv: list[str] | None = None) -> int:
    """Run one verb; a ``PtpnetError``, or an ``OSError`` from the files and folders it reads
    and writes (an output path that is a file, a cache folder that cannot be made, a full
    disk), is reported as one line on stderr with exit code 2."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except PtpnetError as exc:
        print(f"ptpnet {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # Output piped into `head` and the like: stop quietly, as Unix tools do.
        sys.stderr.close()
        return 0
    except OSError as exc:  # after BrokenPipeError, which is one
        print(f"ptpnet {args.command}: error: {describe_os_error(exc)}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
