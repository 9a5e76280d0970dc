"""Give the records committed before they carried a provenance one, from git.

    .venv/bin/python benchmarks/backfill_provenance.py

Run once, when the provenance fields were introduced: re-running the benchmarks behind
these records takes hours (AVR under simavr, 10M sanitized inputs per model). Each
record without a "provenance" gets the commit that last changed it (`git log`), the
command its script documents for it, and "recorded": "afterwards from git log ...". A
record that has a provenance is left alone, so this never overwrites a real one.

It also merges the per-model AVR runs (`bench_mcu.py --per-model`, formerly kept under
benchmarks/results/mcu/parts/) into one record per task, benchmarks/results/mcu/TASK-avr.json,
the only copy kept: the per-model files were a resume cache.
"""

from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

from provenance import _git, backfill  # noqa: E402
from shipped import SHIPPED_DIRS, models_of  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results"
OLD_PARTS = RESULTS / "mcu" / "parts"


def show(args: list[str]) -> str:
    return "hypersnn-codegen " + " ".join(shlex.quote(a) for a in args)


def rel(p: Path) -> str:
    return str(p.relative_to(ROOT))


def hostile_command(path: Path, r: dict) -> str:
    return show(["verify", r["model"], "--episodes", "0", "--random-inputs", str(r["random_inputs"]), "--sanitize",
                 "--quiet", "--json", rel(path)])


def mcu_command(path: Path, r: dict) -> str:
    models = list(dict.fromkeys(x["model"] for x in r["results"]))
    targets = list(dict.fromkeys(x["target"] for x in r["results"]))
    return show(["mcu", *models, "--target", ",".join(targets), "--json", rel(path)])


def classification_command(path: Path, r: dict) -> str | list[str]:
    import bench_classify

    if path.name == "report.json":
        return show(bench_classify.report_args())
    if path.name == "times.json":
        return [show(bench_classify.commands(*m)["train"]) for m in bench_classify.MODELS]
    for m in bench_classify.MODELS:
        for step, args in bench_classify.commands(*m).items():
            if args[-1] == rel(path):
                return show(args)
    raise SystemExit(f"{rel(path)}: no command of bench_classify.py writes it")


def merge_avr_parts() -> list[Path]:
    """TASK-avr.json from the per-model files, in models_of order; the merged files."""
    merged = []
    for task, d in SHIPPED_DIRS.items():
        parts = [OLD_PARTS / f"{d}-avr-{Path(m).stem}.json" for m in models_of(task)]
        parts = [p for p in parts if p.exists()]
        out = RESULTS / "mcu" / f"{d}-avr.json"
        if not parts or out.exists():
            continue
        results, commands, commits = [], [], {}
        for p in parts:
            r = json.loads(p.read_text())
            results += r["results"]
            commands.append(show(["mcu", r["results"][0]["model"], "--target", "avr", "--json", rel(p)]))
            commits[r["results"][0]["model"]] = backfill(p, "", "")["commit"]
        latest = _git("log", "-1", "--format=%H", "--", *[rel(p) for p in parts])
        record = {"results": results, "provenance": {
            "commit": latest, "command": commands, "versions": None, "commits": commits,
            "recorded": "afterwards from git log of the per-model files benchmarks/results/mcu/parts/ "
                        f"({d}-avr-*.json; each model's commit in 'commits', 'commit' is the latest) merged into "
                        "one record by benchmarks/backfill_provenance.py; the commands are the ones "
                        "benchmarks/bench_mcu.py --per-model documents; versions were not recorded"}}
        out.write_text(json.dumps(record, indent=2) + "\n")
        merged.append(out)
    return merged


def main() -> None:
    merged = merge_avr_parts()
    for path in sorted(RESULTS.rglob("*.json")):
        if path.is_relative_to(OLD_PARTS) or path in merged:
            continue
        r = json.loads(path.read_text())
        if "provenance" in r:
            continue
        kind = path.parent.name
        if kind == "energy":
            print("left for benchmarks/energy_report.py (2 minutes) to rewrite:", rel(path))
            continue
        if kind == "models":
            cmd, script = [r["commands"][k] for k in ("train", "evaluate", "verify")], "benchmarks/reproduce_results.py"
        elif kind == "hostile":
            cmd, script = hostile_command(path, r), "benchmarks/bench_hostile.py"
        elif kind == "mcu":
            cmd, script = mcu_command(path, r), "benchmarks/bench_mcu.py"
        elif kind == "classification":
            cmd, script = classification_command(path, r), "benchmarks/bench_classify.py"
        else:
            raise SystemExit(f"{rel(path)}: which script wrote it? (energy records are rewritten by energy_report.py)")
        r["provenance"] = backfill(path, cmd, script)
        path.write_text(json.dumps(r, indent=2, sort_keys=kind == "models") + "\n")
        print("backfilled", rel(path))


if __name__ == "__main__":
    main()
