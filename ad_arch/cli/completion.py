"""``ad completion bash|zsh|tcsh``: the shell's completion script for ``ad``, made by shtab from
the parser with every command's arguments (the plugins' too, as installed when it is run).

    ad completion bash > ~/.local/share/bash-completion/completions/ad
    ad completion zsh > "${fpath[1]}/_ad"

The script is static: run the command again after installing a package that adds commands.
"""

from __future__ import annotations

import argparse
import sys

from .command import Command

SHELLS = ("bash", "zsh", "tcsh")


def cmd_completion(args: argparse.Namespace) -> int:
    import shtab

    parser = args.every_command_parser()
    sys.stdout.write(shtab.complete(parser, shell=args.shell))
    return 0


def _completion_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("shell", choices=SHELLS, help="the shell to complete in")
    parser.epilog = ("bash: `ad completion bash > ~/.local/share/bash-completion/completions/ad`; "
                     "zsh: `ad completion zsh > \"${fpath[1]}/_ad\"`; run it again after installing a plugin")
    parser.set_defaults(handler=cmd_completion)


COMPLETION = Command("completion", "print the shell completion script (bash, zsh, tcsh)", _completion_arguments)
