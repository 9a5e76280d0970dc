"""`export --format platformio`: the arduino format's tree plus library.json and the example's
platformio.ini. library.json against PlatformIO's published field list, and then read by
PlatformIO 6.2.0 itself, offline: its manifest parser and schema, `pio pkg pack`, and `pio pkg
install` of the example's lib_deps (the symlink:// local folder). `pio run` cannot run here:
it downloads the platforms' toolchains (../shared/notes/ecosystem.md); the Uno build of the
same sketch is tests/test_format_arduino.py's.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tarfile
from pathlib import Path

import pytest

from conftest import ROOT, run_cli

from hypersnn_codegen import __version__
from hypersnn_codegen.codegen.formats import package
from hypersnn_codegen.errors import HypersnnError
from hypersnn_codegen.model.checkpoint import load

CARTPOLE = ROOT / "examples" / "cartpole" / "snn8-hdc.pt"
PIO = "PlatformIO 6.2.0 (pip install platformio==6.2.0, in the test extra) reads the manifests in this test"

# library.json's fields and their types, as PlatformIO documents them (docs.platformio.org,
# "library.json": $schema ... build; platformio-core's platformio/assets/schema/library.json
# for the types and lengths). str_or_list: a string or an array of strings.
LIBRARY_JSON = {"$schema": str, "name": str, "version": str, "description": str, "keywords": "str_or_list",
                "homepage": str, "repository": dict, "authors": (dict, list), "license": str,
                "frameworks": "str_or_list", "platforms": "str_or_list", "headers": "str_or_list",
                "examples": list, "dependencies": (dict, list), "export": dict, "scripts": dict, "build": dict}
BUILD_FIELDS = {"flags", "unflags", "includeDir", "srcDir", "srcFilter", "extraScript", "libArchive", "libLDFMode",
                "libCompatMode", "builder"}
SEMVER = re.compile(r"(0|[1-9]\d*)\.(0|[1-9]\d*)\.(0|[1-9]\d*)(-[0-9A-Za-z.-]+)?(\+[0-9A-Za-z.-]+)?\Z")


def tree(name="cartpole", fmt="platformio"):
    return package(load(CARTPOLE), name, CARTPOLE.name, fmt)


def write(files: dict, d: Path) -> Path:
    for rel, body in files.items():
        (d / rel).parent.mkdir(parents=True, exist_ok=True)
        (d / rel).write_text(body)
    return d


def test_the_tree_is_the_arduino_library_plus_platformios_files():
    files, commit = tree()
    lib, _ = tree(fmt="arduino")
    assert commit == "library.json"
    assert sorted(set(files) - set(lib)) == ["examples/SerialAction/platformio.ini", "library.json"]
    assert all(files[p] == lib[p] for p in lib)  # the Arduino library's bytes, unchanged


def is_str_or_list(v) -> bool:
    return isinstance(v, str) or (isinstance(v, list) and all(isinstance(x, str) for x in v))


@pytest.mark.parametrize("name", ["cartpole", "Policy_T4", "p" * 41])
def test_library_json_follows_the_published_field_list(name):
    files, _ = tree(name)
    doc = json.loads(files["library.json"])
    assert set(doc) <= set(LIBRARY_JSON), set(doc) - set(LIBRARY_JSON)
    for key, kind in LIBRARY_JSON.items():
        if key in doc:
            assert is_str_or_list(doc[key]) if kind == "str_or_list" else isinstance(doc[key], kind), key
    assert set(doc.get("build", {})) <= BUILD_FIELDS
    assert doc["name"] == f"HyperSNN_{name}" and len(doc["name"]) <= 50 and not re.search(r"[:;/,@<>]", doc["name"])
    assert SEMVER.match(doc["version"]) and len(doc["version"]) <= 20
    assert 0 < len(doc["description"]) <= 255
    assert all(re.fullmatch(r"[a-z\d\-_+. ]{1,50}", k) for k in doc["keywords"])
    for header in doc["headers"]:
        assert f"src/{header}" in files
    for example in doc["examples"]:
        assert re.fullmatch(r"[a-zA-Z\d\-_/. ]+", example["name"])
        assert all(f"{example['base']}/{f}" in files for f in example["files"])


def test_a_name_too_long_for_platformio_is_refused_in_one_line(tmp_path):
    with pytest.raises(HypersnnError, match="at most 50"):
        tree("p" * 42)
    tree("p" * 42, fmt="arduino")  # Arduino allows 63 characters: only PlatformIO refuses it
    r = run_cli("export", CARTPOLE, "--format", "platformio", "--name", "p" * 42, "--out", tmp_path / "out")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    assert not (tmp_path / "out").exists()


def test_the_ini_uses_the_library_by_its_local_folder():
    files, _ = tree()
    ini = files["examples/SerialAction/platformio.ini"]
    assert "lib_deps = HyperSNN_cartpole=symlink://../.." in ini  # the example's ../.. is the library
    assert re.search(r"^\[env:uno\]\nplatform = atmelavr\nboard = uno$", ini, re.M)
    assert "src_dir = ." in ini and "framework = arduino" in ini


# ----------------------------------------------------------------------------- PlatformIO itself

# Run in a child with its own PLATFORMIO_CORE_DIR: PlatformIO keeps state in ~/.platformio otherwise.
_READ = r"""
import json, sys
from platformio.package.manifest.parser import ManifestParserFactory
from platformio.package.manifest.schema import ManifestSchema
from platformio.project.config import ProjectConfig
from platformio.project.options import ProjectOptions

lib, ini = sys.argv[1], sys.argv[2]
out = {}
for manifest in ("library.json", "library.properties"):
    parsed = ManifestParserFactory.new_from_file(f"{lib}/{manifest}").as_dict()
    out[manifest] = ManifestSchema().load_manifest(parsed)  # raises ManifestValidationError
config = ProjectConfig(ini)
out["unknown_options"] = [f"{s}.{o}" for s in config.sections() for o in config.options(s)
                          if ("platformio" if s == "platformio" else "env") + "." + o not in ProjectOptions]
out["lib_deps"] = {s: config.get(s, "lib_deps") for s in config.sections() if s.startswith("env:")}
print(json.dumps(out))
"""


def pio(args: list[str], cwd: Path, core: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PLATFORMIO_CORE_DIR": str(core), "PLATFORMIO_SETTING_ENABLE_TELEMETRY": "No"}
    return subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


@pytest.fixture
def exported(tmp_path):
    try:
        import platformio  # noqa: F401
    except ImportError:
        pytest.fail(PIO)
    lib = tmp_path / "HyperSNN_cartpole"
    r = run_cli("export", CARTPOLE, "--format", "platformio", "--name", "cartpole", "--out", lib)
    assert r.returncode == 0, r.stderr
    return lib


def test_platformio_reads_the_manifests_and_the_ini(exported, tmp_path):
    ini = exported / "examples" / "SerialAction" / "platformio.ini"
    r = pio([sys.executable, "-c", _READ, str(exported), str(ini)], tmp_path, tmp_path / "core")
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    doc = out["library.json"]
    assert (doc["name"], doc["version"]) == ("HyperSNN_cartpole", __version__)
    assert doc["headers"] == ["HyperSNN_cartpole.h", "cartpole.h"] and doc["platforms"] == ["*"]
    assert out["library.properties"]["name"] == "HyperSNN_cartpole"  # the Arduino manifest reads too
    assert out["unknown_options"] == []
    assert set(out["lib_deps"]) == {"env:uno", "env:nucleo_f401re"}
    assert all(v == ["HyperSNN_cartpole=symlink://../.."] for v in out["lib_deps"].values())


def test_pio_packs_the_library_and_installs_the_examples_dependency(exported, tmp_path):
    core = tmp_path / "core"
    bin_dir = Path(sys.executable).parent
    packed = tmp_path / "packed"
    packed.mkdir()
    r = pio([str(bin_dir / "pio"), "pkg", "pack", str(exported)], packed, core)  # validates the manifest too
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    (tarball,) = packed.glob("*.tar.gz")
    with tarfile.open(tarball) as t:
        assert {"library.json", "src/HyperSNN_cartpole.h", "src/cartpole.h"} <= set(t.getnames())
    example = exported / "examples" / "SerialAction"
    r = pio([str(bin_dir / "pio"), "pkg", "install", "-d", str(example), "-e", "uno", "--no-save",
             "-l", "HyperSNN_cartpole=symlink://../.."], example, core)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert "HyperSNN_cartpole@" in r.stdout and "has been installed" in r.stdout
    link = example / ".pio" / "libdeps" / "uno" / "HyperSNN_cartpole.pio-link"
    assert link.is_file()
