"""The exported NIR graphs run by other semantics than ours, against the reference, for every
shipped spiking model (issue 20's acceptance):

    nice -n 10 .venv/bin/python benchmarks/bench_nir.py [--episodes 20] [--random 100000] [--models GLOB]

For each model: the graph `hypersnn-codegen export MODEL --format nir` writes (into
benchmarks/out/nir/, not committed), read back by nir.read, on verify's kinds of input (the states the reference policy visits
in --episodes closed-loop episodes from seed 0, or a classifier's test set; every edge
value; --random random inputs), compared with the reference in actions, Output scores and
spike counts per layer, under
  (a) NIR's literal IF (tests/nir_sim.py: v > v_threshold, reset to v_reset, dt = 1), and
  (b) snnTorch 1.0.0's NIR import (nirtorch 2.6): as released (it cannot run an IF graph),
      and with its IF mapping as snnTorch PRs 395/452 make it, on the graph with one
      threshold per layer (formats.nir.uniform_thresholds).
Writes benchmarks/results/nir.json (with its provenance: commit, versions, command) and
benchmarks/results/nir.md (the table docs/nir.md quotes), and prints the table.
"""

from __future__ import annotations

import argparse
import fnmatch
import io
import json
import shlex
import sys
import time
from importlib import metadata
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
RESULT = ROOT / "benchmarks" / "results" / "nir.json"
TABLE = ROOT / "benchmarks" / "results" / "nir.md"
SCRIPT = "benchmarks/bench_nir.py"
sys.path.insert(0, str(ROOT / "benchmarks"))
sys.path.insert(0, str(ROOT / "tests"))
import nir_sim  # noqa: E402
from provenance import provenance, run_cli, show  # noqa: E402

OUT = ROOT / "benchmarks" / "out" / "nir"  # the exported graphs (not committed)

MODELS = sorted(str(p.relative_to(ROOT)) for p in ROOT.glob("examples/*/snn*.pt"))


def differences(model, obs: np.ndarray, run) -> dict:
    """{what: rows of obs where the run differs from the reference}, or {"error": ...}."""
    from hypersnn_codegen.codegen.formats.nir import scores

    tr = model.trace_batch(obs)
    try:
        got, counts = run(tr["input_q"])
    except Exception as e:  # a graph the importer cannot take: recorded, not raised
        return {"error": f"{type(e).__name__}: {str(e).splitlines()[0][:160]}"}
    out = {"actions": int(np.count_nonzero(nir_sim.actions(got) != tr["action"])),
           "scores": int(np.count_nonzero((got != scores(model, tr)).any(axis=1)))}
    for k, c in enumerate(counts.values()):  # the IF nodes / spiking modules, in layer order
        out[f"layer{k}_counts"] = int(np.count_nonzero((c != tr[f"layer{k}_counts"]).any(axis=1)))
    return out


def export_args(path: str) -> list[str]:
    name = path.removeprefix("examples/").removesuffix(".pt").replace("/", "_").replace("-", "_")
    return ["export", path, "--format", "nir", "--out", str((OUT / name).relative_to(ROOT)), "--name", name]


def measure(path: str, episodes: int, random: int) -> dict:
    """The graph as the command wrote it (read back by nir.read) against the reference."""
    import nir

    from hypersnn_codegen.codegen.formats import nir as nir_format
    from hypersnn_codegen.model.checkpoint import load

    t0 = time.perf_counter()
    args = export_args(path)
    run_cli(args)
    written = (ROOT / args[-3] / f"{args[-1]}.nir").read_bytes()
    model = load(ROOT / path)
    assert written == nir_format.nir_bytes(model), "the command's file is the format's bytes"
    buf = io.BytesIO(written)
    g = nir.read(buf)
    parts = nir_sim.verify_inputs(str(ROOT / path), episodes, random)
    obs = np.concatenate(list(parts.values()))
    xq = nir_sim.quantize(g.metadata, obs)
    assert np.array_equal(xq, model.trace_batch(obs)["input_q"]), "the metadata's quantizer rule"
    shared = nir_format.uniform_thresholds(g)
    rec = {"model": path, "config": str(g.metadata["config"]), "T": int(g.metadata["time_steps"]),
           "dtype": str(g.metadata["dtype"]), "exact_with_nir_if": bool(g.metadata["exact_with_nir_if"]),
           "file_bytes": len(buf.getvalue()), "inputs": {k: int(len(v)) for k, v in parts.items()},
           "compared": int(len(obs)),
           "nir_literal_if": differences(model, obs, lambda x: nir_sim.simulate(g, x)),
           "snntorch_released": differences(model, obs[:1], lambda x: nir_sim.snntorch_run(shared, x, released=True)),
           "snntorch_per_neuron_thresholds": differences(model, obs[:1], lambda x: nir_sim.snntorch_run(g, x)),
           "snntorch": differences(model, obs, lambda x: nir_sim.snntorch_run(shared, x))}
    rec["seconds"] = round(time.perf_counter() - t0, 1)
    return rec


def cell(d: dict, n: int) -> str:
    if "error" in d:
        return "cannot run"
    counts = ", ".join(f"{d[k]:,}" for k in sorted(d) if k.endswith("_counts"))
    return f"{d['actions']:,} / {d['scores']:,} / {counts}"


def table(records: list[dict]) -> str:
    head = ("| model | T | stored as | inputs compared | NIR's literal IF: actions / scores / counts per layer "
            "| snnTorch import: actions / scores / counts per layer |\n|---|---|---|---|---|---|\n")
    rows = [f"| {r['model'].removeprefix('examples/')} | {r['T']} | {r['dtype']} | {r['compared']:,} | "
            f"{cell(r['nir_literal_if'], r['compared'])} | {cell(r['snntorch'], r['compared'])} |" for r in records]
    errors = sorted({r["snntorch"]["error"] for r in records if "error" in r["snntorch"]})
    notes = "".join(f"\n\"cannot run\" (snnTorch): {e}" for e in errors)
    return head + "\n".join(rows) + "\n" + notes + ("\n" if notes else "")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--random", type=int, default=100_000)
    ap.add_argument("--models", default="*", help="glob over the shipped models' paths")
    a = ap.parse_args()
    records = []
    for path in MODELS:
        if not fnmatch.fnmatch(path, a.models):
            continue
        rec = measure(path, a.episodes, a.random)
        print(f"[{rec['seconds']:6.1f} s] {path}: {json.dumps({k: rec[k] for k in ('nir_literal_if', 'snntorch')})}",
              flush=True)
        records.append(rec)
    command = "nice -n 10 .venv/bin/python " + " ".join(shlex.quote(x) for x in [SCRIPT, *sys.argv[1:]])
    # the record's commands: the exports whose files were simulated (the script ran them)
    prov = provenance([show(export_args(r["model"])) for r in records], f"{SCRIPT} ({command})")
    prov["versions"].update({p: metadata.version(p) for p in ("nir", "snntorch", "nirtorch", "h5py")})
    RESULT.write_text(json.dumps({"provenance": prov, "script": command, "models": records}, indent=2) + "\n")
    text = table(records)
    TABLE.write_text(f"<!-- written by {command} -->\n\n{text}")
    print(text)


if __name__ == "__main__":
    main()
