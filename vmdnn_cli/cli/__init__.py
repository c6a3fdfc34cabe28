"""The `vmdnn` command: the root app only registers the subcommands.

    vmdnn --help
    vmdnn collect --split tr --trials 200
"""

from __future__ import annotations

import sys

import typer

from vmdnn_cli.errors import VMDNNError

app = typer.Typer(
    name="vmdnn",
    help="Reproduce Hwang & Tani's VMDNN on a simulated iCub: collect tutored trials, "
    "pretrain and train the network, evaluate it closed-loop, occlude its vision, analyse it.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _register() -> None:
    from vmdnn_cli.cli import analyze, collect, dagger, evaluate, occlude, pretrain, reproduce, train

    for module in (collect, pretrain, train, dagger, evaluate, occlude, analyze, reproduce):
        module.register(app)


_register()


def main() -> None:
    """Console-script entry: user errors become one line on stderr and exit status 2."""
    try:
        app(standalone_mode=True)
    except VMDNNError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
