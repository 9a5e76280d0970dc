"""`--format arduino`: an Arduino library folder (library format 1.5).

    library.properties                 the manifest (written last: the IDE knows a library by it)
    src/HyperSNN_NAME.h                the header a sketch includes: one line, including NAME.h
    src/NAME.h, src/hypersnn_runtime.h the header export's bytes, unchanged
    examples/SerialAction/SerialAction.ino
                                       reads the sensors (a stub), acts, prints the action

Copied into the sketchbook's libraries/ folder (or added as the --zip file, whose entries sit
in NAME/), it appears as the library HyperSNN_NAME with the example under File > Examples.
Only src/ is compiled and on the include path, so two such libraries of two models work in one
sketch: each brings the same hypersnn_runtime.h, and the runtime's include guard and version
check keep them one (a runtime of another version stops the build with its #error).
"""

from __future__ import annotations

import textwrap

import jinja2

from hypersnn_codegen.envs.problem import interface
from hypersnn_codegen.codegen.render import comment_text, macro_prefix
from hypersnn_codegen.codegen.resources import formats_template_dir
from hypersnn_codegen.configs import CONFIGS
from hypersnn_codegen.errors import HypersnnError
from hypersnn_codegen.model.layers.cformat import LINE_WIDTH

HELP = "an Arduino library: library.properties, src/, examples/SerialAction/SerialAction.ino"

MANIFEST = "library.properties"
EXAMPLE = "SerialAction"
# library.properties requires a url. The project publishes none yet: a reserved domain
# (RFC 2606, never resolves) says so rather than pointing at a page that is not this one.
URL = "https://hypersnn-codegen.invalid/"
# The Library Manager's categories (Arduino library specification, rev. 2.2): a model is this one.
CATEGORY = "Data Processing"


def library_name(name: str) -> str:
    """The library's name, folder and main header (without .h): HyperSNN_NAME. A C identifier
    with a letter first, so a valid Arduino library name (letters, digits, '_'; at most
    9 + 48 characters of the 63 allowed)."""
    return f"HyperSNN_{name}"


def check(model) -> None:
    pass  # every model makes a library; whether it fits a board is the board's build to say


def check_name(name: str) -> None:
    """The one name that cannot be a library: HyperSNN_runtime.h is hypersnn_runtime.h on a
    file system that ignores case (Windows, macOS), and the two headers sit in one folder."""
    if library_name(name).lower() + ".h" == "hypersnn_runtime.h":
        raise HypersnnError(f"--name {name}: the library's header {library_name(name)}.h would be "
                            "the runtime header hypersnn_runtime.h where case is ignored: choose another --name")


def wrap(text: str, prefix: str = " * ", width: int = LINE_WIDTH) -> str:
    """`text` as comment lines of at most `width` columns, each starting with `prefix`."""
    return "\n".join(textwrap.wrap(text, width=width, initial_indent=prefix, subsequent_indent=prefix,
                                    break_long_words=True, break_on_hyphens=False))


def environment() -> jinja2.Environment:
    """The formats' templates (templates/formats/), loaded as codegen/render.py loads the C's."""
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(formats_template_dir())),
                             undefined=jinja2.StrictUndefined, keep_trailing_newline=True,
                             trim_blocks=False, lstrip_blocks=False, autoescape=False)
    env.filters["wrap"] = wrap
    return env


def context(ex) -> dict:
    """What the library's templates read: names, the model's shape, and its task in words."""
    model = ex.model
    task = str(model.info.get("task", "an unknown task"))
    config = str(model.info.get("config", ""))
    label = CONFIGS[config].label if config in CONFIGS else config
    # the time steps of a spiking model (its first layer after the input quantizer has T)
    T = getattr(model.layers[1], "T", None) if model.integer_entry and len(model.layers) > 1 else None
    what = comment_text(f"{task}, {config}" + (f", T = {T}" if T is not None else ""))
    return {"name": ex.name, "NAME": macro_prefix(ex.name), "library": library_name(ex.name),
            "header": ex.header_file, "source": comment_text(ex.source), "version": ex.version,
            "what": what, "label": comment_text(label), "n_inputs": model.n_inputs,
            "n_actions": model.n_actions, "io": interface(task, model.n_inputs, model.n_actions),
            "url": URL, "category": CATEGORY, "example": EXAMPLE, "comment": comment_text}


def library_files(ex, ctx: dict) -> dict[str, str]:
    """The Arduino library's files but its manifest (platformio adds its own beside them)."""
    env = environment()
    lib = ctx["library"]
    out = {f"src/{f}": text for f, text in ex.header.items()}
    out[f"src/{lib}.h"] = env.get_template("arduino/library_header.h.j2").render(**ctx)
    out[f"examples/{EXAMPLE}/{EXAMPLE}.ino"] = env.get_template("arduino/SerialAction.ino.j2").render(**ctx)
    return out


def files(ex) -> dict[str, str]:
    check_name(ex.name)
    ctx = context(ex)
    out = library_files(ex, ctx)
    out[MANIFEST] = environment().get_template("arduino/library.properties.j2").render(**ctx)
    return dict(sorted(out.items()))


def commit(ex) -> str:
    return MANIFEST


def folder(ex) -> str:
    """--zip's top folder: the library's name, the folder the IDE's "Add .ZIP Library"
    creates in libraries/ (the specification wants the folder named as the library)."""
    return library_name(ex.name)
