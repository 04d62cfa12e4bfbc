"""The console's side of the ``gazewoz`` command: session, sim, hye, protocol, demo/woz and batch.

``gazewoz.py`` at the repository root composes these with the coding workstation's commands.
"""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    from . import batch_cmd, hye_cmd, protocol_cmd, session_cmd, sim_cmd, woz_cmd

    session_cmd.register(sub)
    sim_cmd.register(sub)
    hye_cmd.register(sub)
    protocol_cmd.register(sub)
    woz_cmd.register(sub)
    batch_cmd.register(sub)
