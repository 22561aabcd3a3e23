"""The command registry, the ``easnet`` parser and program, and the one place errors become exit codes.

A command is registered with its help text and a function adding its options::

    def _train_arguments(parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--epochs", type=int, default=10)

    @register("train", "train the supernet", _train_arguments)
    def _train(args: argparse.Namespace) -> int:
        ...
        return EXIT_OK

``run`` functions unpack the namespace and call library code with plain values; no library logic lives here.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from easnet_search import __version__
from easnet_search.extras import MissingExtra

log = logging.getLogger(__name__)

PROG = "easnet"
EXIT_OK = 0
EXIT_FAILURE = 1  # the command could not do its work (a file it needs is missing or unreadable, ...)
EXIT_USAGE = 2  # what argparse itself exits with on bad arguments; also bad values and budgets nothing meets
EXIT_INTERRUPTED = 130

ArgumentsFn = Callable[[argparse.ArgumentParser], None]
RunFn = Callable[[argparse.Namespace], int]


@dataclass(frozen=True)
class Command:
    """One ``easnet`` subcommand: its help text, how to add its arguments, and how to run it."""

    name: str
    help: str
    add_arguments: ArgumentsFn
    run: RunFn


COMMANDS: dict[str, Command] = {}


class CommandError(RuntimeError):
    """A command cannot do its work for a reason the user can fix (the message says which); exit 1."""


def _no_arguments(parser: argparse.ArgumentParser) -> None:
    """Add nothing (for commands without options)."""


def register(name: str, help: str, add_arguments: ArgumentsFn = _no_arguments) -> Callable[[RunFn], RunFn]:
    """Decorator registering ``run`` as subcommand ``name``, with options added by ``add_arguments``."""

    def decorator(run: RunFn) -> RunFn:
        if name in COMMANDS:
            raise ValueError(f"easnet command {name!r} is registered twice")
        COMMANDS[name] = Command(name=name, help=help, add_arguments=add_arguments, run=run)
        return run

    return decorator


def configure_logging(verbosity: int) -> None:
    """Send log records to stderr: warnings by default, INFO with ``-v``, DEBUG with ``-vv``."""
    level = logging.WARNING if verbosity <= 0 else logging.INFO if verbosity == 1 else logging.DEBUG
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    logging.getLogger("easnet_search").setLevel(level)


def add_verbose_option(parser: argparse.ArgumentParser, default: object = 0) -> None:
    """``-v/--verbose`` (repeatable)."""
    parser.add_argument(
        "-v", "--verbose", action="count", default=default, help="log more to stderr (-v: info, -vv: debug)"
    )


def build_parser() -> argparse.ArgumentParser:
    """The ``easnet`` parser, with one subparser per registered command."""
    parser = argparse.ArgumentParser(prog=PROG, description="EASNet stereo-matching supernet tools")
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    add_verbose_option(parser)
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for command in COMMANDS.values():
        sub = subparsers.add_parser(command.name, help=command.help, description=command.help)
        add_verbose_option(sub, default=argparse.SUPPRESS)  # `easnet info -v` as well as `easnet -v info`
        command.add_arguments(sub)
        sub.set_defaults(_run=command.run)
    return parser


def _exit_code(code: object) -> int:
    """``SystemExit.code`` as an int (None is success, a message is failure)."""
    if code is None:
        return EXIT_OK
    if isinstance(code, int):
        return code
    print(code, file=sys.stderr)
    return EXIT_FAILURE


def parse(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> argparse.Namespace | int:
    """Parsed arguments, or the exit code argparse wanted (after --help, --version or a usage error)."""
    try:
        return parser.parse_args(argv)
    except SystemExit as exc:
        return _exit_code(exc.code)


def run_command(prog: str, run: RunFn, args: argparse.Namespace) -> int:
    """Call ``run``; every failure becomes one line on stderr and a non-zero exit code, never a traceback.

    ``ValueError`` (bad input, a budget nothing meets) exits 2; a missing or unreadable file (``OSError``, the
    real pairs' ``RealPairsError`` among them), a supernet that cannot be loaded, an optional extra that is not
    installed (``MissingExtra``) and any other error exit 1. ``-vv`` logs the traceback too.
    """
    try:
        return int(run(args))
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except ValueError as exc:
        log.debug("%s failed", prog, exc_info=True)
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except (OSError, CommandError, MissingExtra) as exc:
        log.debug("%s failed", prog, exc_info=True)
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    except Exception as exc:  # a bug or an unforeseen failure: still one line, the traceback at -vv
        log.debug("%s failed", prog, exc_info=True)
        print(f"{prog}: error: {type(exc).__name__}: {exc} (run with -vv for the traceback)", file=sys.stderr)
        return EXIT_FAILURE


def run_program(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> int:
    """Parse ``argv`` (default ``sys.argv[1:]``), set up logging, run the parsed ``_run``; its exit code."""
    args = parse(parser, argv)
    if isinstance(args, int):
        return args
    configure_logging(args.verbose)
    command = getattr(args, "command", None)
    return run_command(f"{parser.prog} {command}" if command else parser.prog, args._run, args)


def main(argv: Sequence[str] | None = None) -> int:
    """``easnet``: parse ``argv`` (default ``sys.argv[1:]``), run the command, return its exit code."""
    return run_program(build_parser(), argv)
