"""`--format platformio`: the Arduino library (formats/arduino.py) with PlatformIO's manifest.

    library.json                          PlatformIO's manifest (written last)
    library.properties, src/, examples/   the arduino format's tree, unchanged
    examples/SerialAction/platformio.ini  the example as a PlatformIO project: the Uno and a
                                          Cortex-M4F board, the library by its local path

PlatformIO reads library.json before library.properties, so one folder serves both tools.
library.json declares no build flags: the library is headers only and needs none (the
-DDECIMAL_DIG=17 of Debian's Arduino build works around Debian's gcc-avr 5.4, not a toolchain
PlatformIO installs). Its fields are PlatformIO's published ones (docs.platformio.org,
"library.json"); no license, homepage or repository: the model is the user's, and the project
publishes no page yet.
"""

from __future__ import annotations

import json

from hypersnn_codegen.codegen.formats import arduino
from hypersnn_codegen.errors import HypersnnError

HELP = "a PlatformIO library: library.json, src/, an example with platformio.ini"

MANIFEST = "library.json"
# PlatformIO's library.json schema (platformio-core, platformio/assets/schema/library.json)
NAME_MAX = 50
DESCRIPTION_MAX = 255
KEYWORDS = ["hypersnn", "spiking neural network", "hyperdimensional computing", "fixed-point", "tinyml",
            "header-only"]


def check(model) -> None:
    pass


def check_name(name: str) -> None:
    arduino.check_name(name)
    lib = arduino.library_name(name)
    if len(lib) > NAME_MAX:
        raise HypersnnError(f"--name {name[:20]}...: the library name {lib[:20]}... has {len(lib)} characters; "
                            f"a PlatformIO library name has at most {NAME_MAX} (a --name of at most "
                            f"{NAME_MAX - len(arduino.library_name(''))})")


def manifest(ex, ctx: dict) -> str:
    """library.json, its fields in the order PlatformIO's documentation lists them."""
    lib = ctx["library"]
    example = arduino.EXAMPLE
    description = (f"The model {ctx['name']} ({ctx['what']}; {ctx['label']}) as header-only fixed-point C, "
                   f"bit-exact with hypersnn-codegen's Python reference: {ctx['name']}_act(obs) gives the action.")
    if len(description) > DESCRIPTION_MAX:  # a long name or task: the library's name says which model
        description = f"{lib}: a model as header-only fixed-point C, bit-exact with hypersnn-codegen's Python " \
                      "reference (HyperSNN)."
    doc = {
        "name": lib,
        "version": ex.version,
        "description": description,
        "keywords": KEYWORDS,
        "authors": [{"name": "hypersnn-codegen", "maintainer": True}],
        "frameworks": "*",  # C99 headers: any framework (Arduino, ESP-IDF, Zephyr, STM32Cube, ...)
        "platforms": "*",
        "headers": [f"{lib}.h", ex.header_file],
        "examples": [{"name": example, "base": f"examples/{example}",
                      "files": [f"{example}.ino", "platformio.ini"]}],
        # `pio pkg pack` leaves out what building the example in place leaves behind
        "export": {"exclude": [f"examples/{example}/.pio"]},
    }
    return json.dumps(doc, indent=2) + "\n"


def files(ex) -> dict[str, str]:
    check_name(ex.name)
    ctx = arduino.context(ex)
    out = arduino.files(ex)
    out[f"examples/{arduino.EXAMPLE}/platformio.ini"] = \
        arduino.environment().get_template("platformio/platformio.ini.j2").render(**ctx)
    out[MANIFEST] = manifest(ex, ctx)
    return dict(sorted(out.items()))


def commit(ex) -> str:
    return MANIFEST


def folder(ex) -> str:
    return arduino.folder(ex)  # the same library, the same folder
