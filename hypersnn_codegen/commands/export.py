"""`hypersnn-codegen export`: write a model as header-only C, or as a library for a build."""

from __future__ import annotations

NAME = "export"


def add_parser(sub) -> None:
    from hypersnn_codegen.codegen.formats import DEFAULT, FORMATS

    e = sub.add_parser(NAME, help="write the model as header-only C (or a library for a build)",
                       description="Render MODEL as header-only fixed-point C into DIR: DIR/NAME.h plus the "
                                   "runtime header it includes (DIR alone compiles); --format wraps the same "
                                   "header bytes for a firmware build or exports the network as NIR "
                                   "(docs/integration.md). Formats: "
                                   + "; ".join(f"{k}: {v}" for k, v in FORMATS.items()) + ".")
    e.add_argument("model", help="checkpoint (.pt)")
    e.add_argument("--out", required=True, help="output directory (with --zip: the ZIP file, NAME.zip)")
    e.add_argument("--name", default=None,
                   help="C prefix for every symbol (default: the file stem as a C identifier)")
    e.add_argument("--format", default=DEFAULT, metavar="|".join(FORMATS),
                   help=f"what to write (default {DEFAULT})")
    e.add_argument("--zip", action="store_true",
                   help="write the export as one ZIP file (--out NAME.zip) with its files in NAME/: "
                        "the Arduino IDE's 'Add .ZIP Library', or a CMake FetchContent URL")
    e.set_defaults(func=run)


def run(a) -> int:
    # late: rendering reads the checkpoint with torch (seconds), which --help does not need
    from hypersnn_codegen.codegen.formats import export

    for p in export(a.model, a.out, a.name, fmt=a.format, as_zip=a.zip):
        print(p)
    return 0
