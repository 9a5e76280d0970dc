"""The `hypersnn-codegen` command: train -> export -> verify -> evaluate -> report.

Errors a user can cause (a bad file, a bad argument, an output that cannot be written)
print one line on stderr and exit 2; `verify` and `mcu` exit 1 when the C and the reference
disagree anywhere. Ctrl-C prints "interrupted" and exits 130. When the reader of stdout goes
away (`hypersnn-codegen verify ... | head -1`) the command stops quietly with status 141
(128 + SIGPIPE, what a shell reports for a program a closed pipe stopped), never 1.
Every file is written through fileio (all-or-nothing, honouring the umask).
"""

from __future__ import annotations

import os
import sys

from hypersnn_codegen import __version__
from hypersnn_codegen.commands import (evaluate, export, mcu, mpc, quantize, report, robustness, sweep, train,
                                       train_classifier, verify)
from hypersnn_codegen.commands.options import Parser
from hypersnn_codegen.errors import HypersnnError

EXIT_BROKEN_PIPE = 141  # 128 + SIGPIPE: stdout's reader went away (not 1, which means a mismatch)

# the subcommands in the order --help lists them: each module has add_parser(sub) and run(args)
COMMANDS = (train, train_classifier, quantize, export, evaluate, verify, report, robustness, mpc, mcu, sweep)


def build_parser() -> Parser:
    p = Parser(prog="hypersnn-codegen",
               description="Train HyperSNN control policies (integer spiking network + "
                           "hyperdimensional output) and export them as bit-exact header-only C.")
    p.add_argument("--version", action="version", version=f"hypersnn-codegen {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    for command in COMMANDS:
        command.add_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help()
            return 2
        args.argv = argv
        status = args.func(args)
        sys.stdout.flush()  # a closed pipe shows here, inside the handlers, not at exit
        return status
    except BrokenPipeError:
        # Python's recipe (docs.python.org/3/library/signal.html, "Note on SIGPIPE"): point
        # stdout at devnull so that the interpreter's last flush cannot fail again
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError, AttributeError):  # stdout is not a file (captured in tests)
            pass
        return EXIT_BROKEN_PIPE
    except HypersnnError as e:
        # one line whatever the message holds (a file name may contain a newline)
        message = str(e).replace("\r", "\\r").replace("\n", "\\n")
        print(f"hypersnn-codegen: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("hypersnn-codegen: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
