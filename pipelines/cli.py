"""The command-line conventions both apps' commands follow (plain argparse, no UI).

Every command's help is its function's docstring (first line short, the rest long); bad input
(a missing, damaged or foreign file, a bad option) is one line on stderr with exit code 2,
never a traceback. ``gazewoz.py`` at the repository root composes the apps' commands into the
one ``gazewoz`` command with ``run``.
"""

from __future__ import annotations

import argparse
import inspect
import sys
from collections.abc import Callable, Sequence
from typing import NoReturn

from pipelines.errors import BAD_INPUT, UserError

EXIT_BAD_INPUT = 2

Command = Callable[[argparse.Namespace], int | None]


class Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        # One line instead of argparse's usage block, as for every other bad input.
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def add_command(sub: argparse._SubParsersAction, name: str, func: Command) -> argparse.ArgumentParser:
    """A subcommand whose help is the function's docstring: first line short, the rest long."""
    doc = inspect.cleandoc(func.__doc__ or "")
    summary, _, details = doc.partition("\n")
    p = sub.add_parser(
        name,
        help=summary,
        description=f"{summary}\n\n{details.strip()}".strip(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.set_defaults(func=func)
    return p


def add_group(sub: argparse._SubParsersAction, name: str, summary: str, description: str) -> argparse._SubParsersAction:
    """A command group (``gazewoz NAME COMMAND``) whose commands are added with ``add_command``."""
    group = sub.add_parser(name, help=summary, description=description)
    return group.add_subparsers(title=f"{name} commands", metavar="COMMAND", required=True, parser_class=Parser)


def add_population(p: argparse.ArgumentParser, default: str, help: str) -> None:
    """``--population``: which split of the simulated identities (train / val / test)."""
    from pipelines.sim.people import SPLITS

    p.add_argument("--population", choices=tuple(SPLITS), default=default, help=help)


def run(parser: argparse.ArgumentParser, argv: Sequence[str]) -> int:
    """Parse ``argv`` and run its command: bad input is one line and exit 2, Ctrl-C exit 130."""
    args = parser.parse_args(list(argv))
    try:
        return int(args.func(args) or 0)
    except BAD_INPUT as e:
        print(f"{parser.prog}: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"{parser.prog}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `gazewoz session info x | head`
        return 0


__all__ = ["EXIT_BAD_INPUT", "Command", "Parser", "UserError", "add_command", "add_group", "add_population", "run"]
