"""gazewoz: Wizard-of-Oz and gaze-coding workstation for human-robot interaction studies.

One command with subcommands; "gazewoz COMMAND --help" explains each. Bad input (a
missing, damaged or foreign file) is reported in one line on stderr with exit code 2.
"""

from __future__ import annotations

import argparse
import inspect
import sys
from collections.abc import Callable, Sequence
from typing import NoReturn

EXIT_BAD_INPUT = 2


class UserError(Exception):
    """Bad input from the user: shown as one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        # One line instead of argparse's usage block, as for every other bad input.
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


Command = Callable[[argparse.Namespace], int | None]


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
    return group.add_subparsers(title=f"{name} commands", metavar="COMMAND", required=True, parser_class=_Parser)


def add_population(p: argparse.ArgumentParser, default: str, help: str) -> None:
    """``--population``: which split of the simulated identities (train / val / test)."""
    from pipelines.sim.people import SPLITS

    p.add_argument("--population", choices=tuple(SPLITS), default=default, help=help)


def build_parser() -> argparse.ArgumentParser:
    from coding import analysis as coding_analysis
    from coding import cli as coding_cli

    from . import batch_cmd, hye_cmd, protocol_cmd, session_cmd, sim_cmd, woz_cmd

    parser = _Parser(prog="gazewoz", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    from pipelines.session import software_version

    parser.add_argument("--version", action="version", version=f"gazewoz {software_version()}")
    sub = parser.add_subparsers(title="commands", metavar="COMMAND", required=True, parser_class=_Parser)
    session_cmd.register(sub)
    sim_cmd.register(sub)
    hye_cmd.register(sub)
    protocol_cmd.register(sub)
    woz_cmd.register(sub)
    coding_cli.register(sub)
    coding_analysis.register(sub)
    batch_cmd.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from coding.cli import route

    parser = build_parser()
    args = parser.parse_args(route(list(sys.argv[1:] if argv is None else argv)))
    from pipelines.session import SessionError

    try:
        return int(args.func(args) or 0)
    except (SessionError, UserError) as e:
        print(f"gazewoz: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("gazewoz: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `gazewoz session info x | head`
        return 0


if __name__ == "__main__":  # `python -m woz.cli`: run the imported module, so its classes are the ones raised
    from woz.cli import main as _main

    sys.exit(_main())
