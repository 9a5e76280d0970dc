"""10,000,000 random and adversarial observations per shipped model, through the C built
with AddressSanitizer and UndefinedBehaviorSanitizer, compared with the reference.

    .venv/bin/python benchmarks/bench_hostile.py [--tasks CartPole-v1,...,classify:digits] [--inputs 10000000]
                                                 [--jobs 2] [--missing-only | --stale-only] [--docs-only]

For each shipped model it runs

    hypersnn-codegen verify MODEL --episodes 0 --random-inputs 10000000 --sanitize --quiet --json FILE

(every edge value of `verify` too: NaN, infinities, -0.0, denormals, +-FLT_MAX, the
quantizer's steps and one ulp either side, mixed across inputs; the random inputs are
half uniform in twice the input range, a quarter near quantization steps, a quarter
arbitrary bit patterns). A sanitizer report ends the command with exit status 3, a
mismatch with 1; either stops this script. Writes benchmarks/results/hostile.md, with the
commit each row was measured at, flagged where the C the model exports today differs from
the C that was checked (each JSON carries `c_sha256`, a digest of the model's header, the
runtime header and the verify shim; records made before it are flagged when the C's sources
changed since their commit).
"""

from __future__ import annotations

import argparse
import functools
from concurrent.futures import ThreadPoolExecutor
import hashlib
import json
import os
import platform
import shlex
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_mcu import c_changed_since  # noqa: E402
from provenance import stamp  # noqa: E402
from shipped import SHIPPED_DIRS, models_of  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "hostile"


def args_for(model: str, inputs: int) -> list[str]:
    out = RESULTS / f"{Path(model).parent.name}-{Path(model).stem}.json"
    return ["verify", model, "--episodes", "0", "--random-inputs", str(inputs), "--sanitize", "--quiet",
            "--json", str(out.relative_to(ROOT))]


@functools.cache
def c_digest(model: str) -> str:
    """SHA-256 of the C `verify` compiles for the model with today's code: its exported files
    and the shim that calls them (the compiler flags are verify's own and part of the command)."""
    from hypersnn_codegen.codegen.render import default_name, render, render_shim
    from hypersnn_codegen.model.checkpoint import build_model, read

    built, name = build_model(read(str(ROOT / model))), default_name(model)
    files = {**render(built, name), "shim.c": render_shim(built, name)}
    h = hashlib.sha256()
    for file, text in sorted(files.items()):
        h.update(f"\0{file}\0".encode() + text.encode())
    return h.hexdigest()


def measured_at(r: dict) -> str:
    """The commit a row was measured at, flagged where today's C for its model differs."""
    commit = r.get("provenance", {}).get("commit") or "not recorded"
    changed = (r["c_sha256"] != c_digest(r["model"]) if "c_sha256" in r
               else commit == "not recorded" or c_changed_since(commit))
    return commit[:10] + (" (**the C has changed since: to be re-run**)" if changed else "")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--tasks", default=",".join(SHIPPED_DIRS))
    ap.add_argument("--inputs", type=int, default=10_000_000)
    ap.add_argument("--docs-only", action="store_true", help="only rewrite the table from the stored JSON")
    ap.add_argument("--missing-only", action="store_true",
                    help="run only the models that have no stored JSON yet, then rewrite the table")
    ap.add_argument("--stale-only", action="store_true",
                    help="run only the models with no stored JSON or one checked with an older C")
    ap.add_argument("--jobs", type=int, default=2, help="commands at once (each uses one core; default 2)")
    a = ap.parse_args()
    models = [m for task in a.tasks.split(",") for m in models_of(task)]
    RESULTS.mkdir(parents=True, exist_ok=True)
    walls = {}
    if not a.docs_only:
        def wanted(m: str) -> bool:
            path = ROOT / args_for(m, a.inputs)[-1]
            if a.missing_only or a.stale_only:
                return not path.exists() or (a.stale_only and "re-run" in measured_at(json.loads(path.read_text())))
            return True
        todo = [m for m in models if wanted(m)]

        def run(model: str) -> None:
            args = args_for(model, a.inputs)
            cmd = "hypersnn-codegen " + " ".join(shlex.quote(x) for x in args)
            t0 = time.perf_counter()
            r = subprocess.run([sys.executable, "-m", "hypersnn_codegen", *args], cwd=ROOT,
                               capture_output=True, text=True)
            walls[model] = time.perf_counter() - t0
            if r.returncode != 0:
                sys.exit(f"failed (exit {r.returncode}): {cmd}\n{r.stderr[-4000:]}{r.stdout[-2000:]}")
            record = json.loads((ROOT / args[-1]).read_text())
            (ROOT / args[-1]).write_text(json.dumps({**record, "c_sha256": c_digest(model)}, indent=2) + "\n")
            stamp(ROOT / args[-1], cmd, "benchmarks/bench_hostile.py", tools=("gcc", "clang"))
            print(f"[{len(walls)}/{len(todo)}, {walls[model]:5.0f} s] {cmd}", flush=True)

        with ThreadPoolExecutor(max(1, a.jobs)) as pool:
            list(pool.map(run, todo))
    rows = ["| model | inputs (random + edge) | mismatches | sanitizer reports | random inputs/s | measured at |",
            "|---|---|---|---|---|---|"]
    total, missing, stale = 0, [], []
    for model in models:
        path = ROOT / args_for(model, a.inputs)[-1]
        if not path.exists():
            missing.append(model)
            continue
        r = json.loads(path.read_text())
        n = r["random_inputs"] + r["edge_inputs"]
        total += n
        bad = r["random_mismatches"] + r["edge_mismatches"]
        at = measured_at(r)
        stale += [model] if "re-run" in at else []
        rows.append(f"| {model} | {r['random_inputs']:,} + {r['edge_inputs']:,} | {bad} | "
                    f"{'none' if r['sanitized'] else 'not sanitized'} | {r['random_comparisons_per_s']:,.0f} | {at} |")
    machine = f"{platform.machine()}, {len(os.sched_getaffinity(0))} cores"
    text = ("# Hostile observations under the sanitizers\n\n"
            "Generated by `.venv/bin/python benchmarks/bench_hostile.py` on " + machine + ". Each row is\n"
            f"`hypersnn-codegen verify MODEL --episodes 0 --random-inputs {a.inputs} --sanitize --quiet --json ...`,\n"
            "which exits 3 on any sanitizer report and 1 on any mismatch; every row ran to the end.\n\n"
            + "\n".join(rows) + f"\n\n{total:,} observations in all.\n"
            + (f"\n**Not run yet**: {', '.join(missing)}.\n" if missing else "")
            + (f"\n**Checked with an older C** (to be re-run): {len(stale)} of {len(models)} models.\n"
               if stale else ""))
    (ROOT / "benchmarks" / "results" / "hostile.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
