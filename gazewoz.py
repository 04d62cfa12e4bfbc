"""gazewoz: Wizard-of-Oz and gaze-coding workstation for human-robot interaction studies.

One command with subcommands; "gazewoz COMMAND --help" explains each. Bad input (a
missing, damaged or foreign file) is reported in one line on stderr with exit code 2.
"""

# The composition root: the one module that imports both apps (woz/ and coding/), which never
# import each other. tests/test_repo.py holds the layers to that.

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence


def build_parser() -> argparse.ArgumentParser:
    from coding.cli import register as register_coding
    from pipelines.cli import Parser
    from pipelines.session import software_version
    from woz.cli import register as register_woz

    parser = Parser(prog="gazewoz", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"gazewoz {software_version()}")
    sub = parser.add_subparsers(title="commands", metavar="COMMAND", required=True, parser_class=Parser)
    register_woz(sub)
    register_coding(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from coding.cli import route
    from pipelines.cli import run

    return run(build_parser(), route(list(sys.argv[1:] if argv is None else argv)))


if __name__ == "__main__":
    sys.exit(main())
