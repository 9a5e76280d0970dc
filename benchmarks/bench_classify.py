"""The digits classifier examples: train, time, evaluate, verify, report; write the docs.

    .venv/bin/python benchmarks/bench_classify.py [--docs-only | --skip-train | --report-only]

Runs, exactly as examples/digits/README.md and docs/classification.md show them:

    hypersnn-codegen train-classifier --data digits --config CONFIG --T T --hidden 128 --seed 0 \
        --out examples/digits/FILE --quiet
    hypersnn-codegen evaluate examples/digits/FILE --backend c --plots docs/classification --json ...
    hypersnn-codegen verify examples/digits/FILE --random-inputs 1000000 --quiet --json ...
    hypersnn-codegen report examples/digits/*.pt --format json --out ...
    hypersnn-codegen mcu examples/digits/FILE --target cortex-m0plus,cortex-m4f --inputs trace,random --random 1000 --json ...

Training one model must take under 60 s on the 2-core machine (the wall time includes the
process start, as a user sees it); the table printed at the end says whether it did.
Writes benchmarks/results/classification/ (each JSON record with its provenance:
commit, versions, command), examples/digits/README.md and
docs/classification.md (template benchmarks/classification.md.in).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results" / "classification"
FIGURES = ROOT / "docs" / "classification"
sys.path.insert(0, str(ROOT / "benchmarks"))
from provenance import provenance, run_cli, show, stamp  # noqa: E402

# The compilers and emulators each command runs (recorded with their versions)
TOOLS = {"evaluate": ("gcc",), "verify": ("gcc",), "mcu": ("arm-none-eabi-gcc", "qemu-system-arm")}
TARGET_S = 60
# (file stem, config, T): the baseline, the headline, and the paper's other T
MODELS = [("mlp-fp32", "mlp-fp32", 1), ("snn8-hdc", "snn8-hdc", 1), ("snn8-hdc-T2", "snn8-hdc", 2)]
# the paper's section 5.2, Classification (8-bit input, 8-bit SNN, HDC output, T = 1..2)
PAPER = [("UCI-HAR (activity, 561 features, 6 classes)", "94.53%"),
         ("ISOLET (speech, 617 features, 26 classes)", "95.77%"),
         ("FashionMNIST (images, 784 pixels, 10 classes)", "85.49%")]


def rel(p: Path) -> str:
    return str(p.relative_to(ROOT))


def commands(stem: str, config: str, T: int) -> dict[str, list[str]]:
    model = f"examples/digits/{stem}.pt"
    return {
        "train": ["train-classifier", "--data", "digits", "--config", config, "--T", str(T), "--hidden", "128",
                  "--seed", "0", "--out", model, "--quiet"],
        "evaluate": ["evaluate", model, "--backend", "c", "--plots", rel(FIGURES),
                     "--json", rel(RESULTS / f"{stem}-evaluate.json")],
        "verify": ["verify", model, "--random-inputs", "1000000", "--quiet",
                   "--json", rel(RESULTS / f"{stem}-verify.json")],
        "mcu": ["mcu", model, "--target", "cortex-m0plus,cortex-m4f", "--inputs", "trace,random", "--random", "1000",
                "--json", rel(RESULTS / f"{stem}-mcu.json")],
    }


def run(args: list[str]) -> float:
    wall = run_cli(args)
    record = next((args[i + 1] for i, a in enumerate(args) if a in ("--json", "--out") and args[i + 1].endswith(".json")),
                  None)
    if record is not None:
        stamp(ROOT / record, show(args), "benchmarks/bench_classify.py", TOOLS.get(args[0], ()))
    return wall


def report_args() -> list[str]:
    return ["report", *[f"examples/digits/{stem}.pt" for stem, _, _ in MODELS], "--format", "json",
            "--out", rel(RESULTS / "report.json")]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--docs-only", action="store_true", help="only rewrite the docs from the stored results")
    ap.add_argument("--skip-train", action="store_true",
                    help="keep the shipped checkpoints and their stored training times; run evaluate, verify, "
                         "mcu and report again (after a change to the C export)")
    ap.add_argument("--report-only", action="store_true",
                    help="run only the report command (seconds: worst-case counts), then rewrite the docs")
    a = ap.parse_args()
    RESULTS.mkdir(parents=True, exist_ok=True)
    if a.report_only:
        run(report_args())
    elif not a.docs_only:
        walls = {}
        for stem, config, T in MODELS:
            cmd = commands(stem, config, T)
            if not a.skip_train:
                walls[stem] = {"train_s": round(run(cmd["train"]), 1)}
            for step in ("evaluate", "verify", "mcu"):
                run(cmd[step])
        run(report_args())
        if not a.skip_train:
            machine = f"{platform.machine()}, {len(os.sched_getaffinity(0))} cores"
            trained = [show(commands(*m)["train"]) for m in MODELS]
            (RESULTS / "times.json").write_text(json.dumps(
                {"machine": machine, "walls": walls,
                 "provenance": provenance(trained, "benchmarks/bench_classify.py")}, indent=2) + "\n")
    write_docs()
    return 0


def load(name: str) -> dict:
    return json.loads((RESULTS / name).read_text())


def write_docs() -> None:
    times = load("times.json")
    rep = {Path(m["path"]).stem: m for m in load("report.json")["models"]}
    rows, summary = [], {}
    for stem, config, T in MODELS:
        ev, ve, mc = load(f"{stem}-evaluate.json")["results"][0], load(f"{stem}-verify.json"), load(f"{stem}-mcu.json")
        ck_meta = json.loads(subprocess.run(
            [sys.executable, "-c", "import json,sys,torch; m=torch.load(sys.argv[1],weights_only=True)['metadata'];"
             "print(json.dumps({k: m[k] for k in ('test_accuracy','wall_time_s','stages')}))",
             str(ROOT / f"examples/digits/{stem}.pt")], capture_output=True, text=True, check=True).stdout)
        r = rep[stem]
        mismatches = ve["mismatches"] + ve["random_mismatches"] + ve["edge_mismatches"]
        mcu_bad = sum(x["mismatches"] for x in mc["results"])
        m0 = next(x for x in mc["results"] if x["target"] == "cortex-m0plus")
        m4 = next(x for x in mc["results"] if x["target"] == "cortex-m4f")
        stages = ", ".join(f"{s['name']} {s['val_accuracy']:.1f}%" for s in ck_meta["stages"])
        summary[stem] = {"accuracy": ev["accuracy"], "train_s": times["walls"][stem]["train_s"],
                         "energy": r["energy_vs_baseline"], "mismatches": mismatches}
        rows.append(f"| `{stem}.pt` | {config} | {T} | {r['structure']} | **{ev['accuracy']:.2f}%** | {stages} | "
                    f"{times['walls'][stem]['train_s']:.1f} s | {r['total_energy_pj'] / 1000:.3f} nJ | "
                    f"{100 * r['energy_vs_baseline']:.2f}% | {ve['test_samples']} + {ve['random_inputs']:,} + "
                    f"{ve['edge_inputs']:,} / {mismatches} | {m0['flash_bytes']:,} / {m4['flash_bytes']:,} | "
                    f"{m0['instructions_per_inference']:,} / {m4['instructions_per_inference']:,} | {mcu_bad} |")
    table = "\n".join([
        "| model | configuration | T | structure | test accuracy (450) | validation accuracy per stage | "
        "training wall time | energy per inference | % of mlp-fp32 | C vs reference: test + random + edge "
        "inputs / mismatches | flash B M0+ / M4F | instructions M0+ / M4F | MCU mismatches |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|", *rows])
    cmds = ["    " + show(commands(stem, config, T)[step]) for step in ("train", "evaluate", "verify", "mcu")
            for stem, config, T in MODELS] + ["    " + show(report_args())]
    paper = "\n".join(f"| {name} | {acc} |" for name, acc in PAPER)
    base, head = summary["mlp-fp32"], summary["snn8-hdc"]
    headline = (f"On scikit-learn's digits (8x8 images, 10 classes, 450 test samples), the `snn8-hdc` classifier "
                f"reaches **{head['accuracy']:.2f}%** against the same network's **{base['accuracy']:.2f}%** in "
                f"`mlp-fp32` ({head['accuracy'] - base['accuracy']:+.2f} points), at "
                f"**{100 * head['energy']:.1f}%** of its modelled energy per inference, and trains in "
                f"{head['train_s']:.0f} s (target {TARGET_S} s). The C agrees with the reference on every input "
                f"tried ({head['mismatches']} mismatches).")
    template = (ROOT / "benchmarks" / "classification.md.in").read_text()
    text = (template.replace("@MACHINE@", times["machine"]).replace("@HEADLINE@", headline)
            .replace("@TABLE@", table).replace("@COMMANDS@", "\n".join(cmds)).replace("@PAPER@", paper))
    (ROOT / "docs" / "classification.md").write_text(text)
    readme = ["# Digits classifier examples", "",
              "Generated by `.venv/bin/python benchmarks/bench_classify.py` on " + times["machine"] + ". Each model",
              "was trained by the command below on scikit-learn's digits (the fixed 1,347 / 450 split of",
              "`datasets.load('digits')`; model selection on a seeded validation part of the 1,347), scored on",
              "the 450 test samples by the exported C, and verified bit-exact against the reference on the test",
              "set, 1,000,000 random inputs and the edge values. docs/classification.md has the whole story.", "",
              table, "", "Commands:", "", *cmds, ""]
    (ROOT / "examples" / "digits" / "README.md").write_text("\n".join(readme))
    print(table)
    print()
    for stem, s in summary.items():
        ok = "yes" if s["train_s"] < TARGET_S else "NO"
        print(f"{stem}: training {s['train_s']:.1f} s (target < {TARGET_S} s: {ok}), accuracy {s['accuracy']:.2f}%")


if __name__ == "__main__":
    sys.exit(main())
