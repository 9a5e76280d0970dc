"""Every shipped model on every microcontroller target: bit-exactness, flash, RAM, stack,
instructions per action. Prints the table and writes docs/mcu.md.

    .venv/bin/python benchmarks/bench_mcu.py [--tasks CartPole-v1,...] [--targets cortex-m0plus,...]
                                             [--jobs 2] [--per-model] [--docs-only]

For each task and target it runs, exactly as printed in docs/mcu.md,

    hypersnn-codegen mcu examples/TASK/*.pt --target TARGET --json benchmarks/results/mcu/TASK-TARGET.json

(a recorded 500-step episode, 10,000 random and all edge inputs, compared value for value
with the reference; then flash, RAM, stack and the instructions, or AVR cycles, of one call
per measurement input: their mean and max, shown as "mean / max"; records made before that
show their one call on the first closed-loop observation, marked "(one call)").
The instruction counts are exact and do not depend on the machine's load, so --jobs
commands run at once. --docs-only rebuilds the table and docs/mcu.md from the stored JSON.
--per-model runs one command per model instead, each writing its own JSON under
benchmarks/results/mcu/parts/ and skipping the models already stored: an AVR run of digits or
LunarLander takes hours, longer than a working session, so the parts are committed as they finish
and a run on a fresh clone resumes from them. When a task's parts are complete they are merged
into results/mcu/TASK-TARGET.json and removed; a task whose TASK-TARGET.json exists is not run
again, so delete it to re-measure.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import platform
import shlex
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from shipped import HEADLINE_STEMS, SHIPPED_DIRS, models_of  # noqa: E402

from hypersnn_codegen.evaluation.on_target import per_action  # noqa: E402
from provenance import stamp  # noqa: E402

TARGETS = ["cortex-m0plus", "cortex-m3", "cortex-m4f", "avr"]
RESULTS = ROOT / "benchmarks" / "results" / "mcu"
PARTS = RESULTS / "parts"  # --per-model: one JSON per model, committed, so a long AVR run resumes


@functools.cache
def avr_problem(model: str) -> str | None:
    """Why the model's header cannot be built for AVR (the check `mcu --target avr` makes
    before building), or None."""
    from hypersnn_codegen.model.checkpoint import build_model, read
    from hypersnn_codegen.codegen.render import avr_table_problem, default_name, render

    name = default_name(model)
    return avr_table_problem(render(build_model(read(str(ROOT / model))), name)[f"{name}.h"])


def models_for(task: str, target: str) -> list[str]:
    """The task's shipped models that can be built for the target."""
    return [m for m in models_of(task) if target != "avr" or avr_problem(m) is None]


def excluded(task: str, target: str) -> list[tuple[str, str]]:
    return [(m, avr_problem(m)) for m in models_of(task) if target == "avr" and avr_problem(m) is not None]


def mcu_args(task: str, target: str) -> list[str]:
    return ["mcu", *models_for(task, target), "--target", target, "--json",
            str((RESULTS / f"{SHIPPED_DIRS[task]}-{target}.json").relative_to(ROOT))]


def run(args: list[str]) -> float:
    cmd = "hypersnn-codegen " + " ".join(shlex.quote(a) for a in args)
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "hypersnn_codegen", *args], cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        sys.exit(f"failed ({r.returncode}): {cmd}\n{r.stderr}{r.stdout}")
    target = args[args.index("--target") + 1]
    tools = ("avr-gcc", "simavr") if target == "avr" else ("arm-none-eabi-gcc", "qemu-system-arm")
    stamp(ROOT / args[args.index("--json") + 1], cmd, "benchmarks/bench_mcu.py", tools)
    print(f"[{wall:6.0f} s] {cmd}", flush=True)
    return wall


def part_path(task: str, target: str, model: str) -> Path:
    return PARTS / f"{SHIPPED_DIRS[task]}-{target}-{Path(model).stem}.json"


def part_args(task: str, target: str, model: str) -> list[str]:
    return ["mcu", model, "--target", target, "--json", str(part_path(task, target, model).relative_to(ROOT))]


def merge_parts(task: str, target: str) -> bool:
    """Once every model of (task, target) has its part, write the one record the docs show,
    benchmarks/results/mcu/TASK-TARGET.json: the parts' results in models_of order, and a
    provenance listing each part's command. Its commit is the oldest part's, so docs/mcu.md
    flags the record when the C changed after any of its runs. False if parts are missing."""
    models = models_for(task, target)
    parts = [part_path(task, target, m) for m in models]
    if not all(p.exists() for p in parts):
        return False
    records = [json.loads(p.read_text()) for p in parts]
    commits = [r["provenance"]["commit"] for r in records]
    dates = {c: subprocess.run(["git", "show", "-s", "--format=%ct", c.removesuffix("-dirty")], cwd=ROOT,
                               capture_output=True, text=True).stdout.strip() for c in commits}
    oldest = min(commits, key=lambda c: (int(dates[c] or 0), c))
    cmds = [r["provenance"]["command"] for r in records]  # as each part was run
    merged = {"results": [r for rec in records for r in rec["results"]],
              "provenance": {**records[commits.index(oldest)]["provenance"], "command": cmds,
                             "recorded": "merged from the per-model records by benchmarks/bench_mcu.py --per-model"}}
    out = RESULTS / f"{SHIPPED_DIRS[task]}-{target}.json"
    out.write_text(json.dumps(merged, indent=2) + "\n")
    for part in parts:
        part.unlink()
    print(f"wrote {out.relative_to(ROOT)} ({len(models)} models)")
    return True


def load(task: str, target: str) -> list[dict] | None:
    """The task's results on the target: the one command's JSON, or else the per-model
    parts stored so far (--per-model), in models_of order."""
    path = RESULTS / f"{SHIPPED_DIRS[task]}-{target}.json"
    if path.exists():
        return json.loads(path.read_text())["results"]
    parts = [part_path(task, target, m) for m in models_for(task, target)]
    got = [r for p in parts if p.exists() for r in json.loads(p.read_text())["results"]]
    return got or None


def missing_models(task: str, target: str) -> list[str]:
    """The task's shipped models the stored record of the target lacks (a record made before
    a model was added), or, without a record, those with no per-model part yet."""
    path = RESULTS / f"{SHIPPED_DIRS[task]}-{target}.json"
    if path.exists():
        stored = {r["model"] for r in json.loads(path.read_text())["results"]}
        return [m for m in models_for(task, target) if m not in stored]
    return [m for m in models_for(task, target) if not part_path(task, target, m).exists()]


def commands_of(task: str, target: str) -> list[list[str]]:
    """The commands whose JSON the table of (task, target) shows."""
    if (RESULTS / f"{SHIPPED_DIRS[task]}-{target}.json").exists():
        return [mcu_args(task, target)]
    return [part_args(task, target, m) for m in models_for(task, target) if part_path(task, target, m).exists()]


def per_action_cell(r: dict, entry: str) -> str:
    """One entry's figure in the table: "mean / max" over the measurement inputs, or, in a
    record made before they were measured, its one call on the first closed-loop
    observation, labelled so (not a made-up max)."""
    unit = " cycles" if r["unit"] == "cycles" and entry == "act" else ""
    mean, most = per_action(r, entry, "mean"), per_action(r, entry, "max")
    if mean is not None:
        return f"{mean:,.0f} / {most:,}{unit}"
    one = per_action(r, entry)
    return "-" if one is None else f"{one:,}{unit} (one call)"


def ratio_cell(r: dict, base: dict | None) -> str:
    """act against the task's mlp-fp32 export on the same target: max over max where both
    records have it, else one call over one call (labelled)."""
    if base is None:
        return "-"
    if per_action(r, "act", "max") is not None and per_action(base, "act", "max") is not None:
        return f"{per_action(r, 'act', 'max') / per_action(base, 'act', 'max'):.3f}"
    return f"{per_action(r) / per_action(base):.3f} (one call)"


def rows_of(task: str, results_by_target: dict[str, list[dict]]) -> list[str]:
    out = ["| model | target | inputs checked | mismatches | flash B (library) | RAM B | stack B | act: mean / max "
           "| act_q: mean / max | act max / mlp-fp32's |", "|---|---|---|---|---|---|---|---|---|---|"]
    by_model: dict[str, list[dict]] = {}
    for target, results in results_by_target.items():
        for r in results:
            by_model.setdefault(r["model"], []).append(r)
    for model in models_of(task):
        for r in by_model.get(model, []):
            base = next((b for b in results_by_target[r["target"]] if b["config"] == "mlp-fp32"), None)
            name = Path(model).stem
            bold = "**" if name in HEADLINE_STEMS.get(task, ()) else ""
            out.append(f"| {bold}{name}{bold} | {r['target']} | {sum(r['inputs'].values()):,} | {r['mismatches']} | "
                       f"{r['flash_bytes']:,} ({r['library_flash_bytes']:,}) | {r['ram_bytes']} | {r['stack_bytes']} | "
                       f"{per_action_cell(r, 'act')} | {per_action_cell(r, 'act_q')} | {ratio_cell(r, base)} |")
    return out


def find(task: str, stem: str, target: str) -> dict:
    for r in load(task, target) or []:
        if Path(r["model"]).stem == stem:
            return r
    raise SystemExit(f"no result for {task} {stem} on {target}: run without --docs-only first")


def worst(r: dict, entry: str = "act") -> tuple[str, int]:
    """An acceptance row's figure: the one call on the first closed-loop observation and,
    where the record has them, the mean and max over the measurement inputs; and the value
    the limit is judged on (the max, else the one call)."""
    one, mean, most = per_action(r, entry), per_action(r, entry, "mean"), per_action(r, entry, "max")
    if most is None:
        return f"{one:,} (one call)", one
    return f"max {most:,}, mean {mean:,.0f} (first step {one:,})", most


def acceptance() -> list[str]:
    cp = {t: find("CartPole-v1", "snn8-hdc", t) for t in ("cortex-m0plus", "cortex-m4f")}
    cpb = {t: find("CartPole-v1", "mlp-fp32", t) for t in ("cortex-m0plus", "cortex-m4f")}
    ll, llb = find("LunarLander-v3", "snn8-T4", "cortex-m4f"), find("LunarLander-v3", "mlp-fp32", "cortex-m4f")
    m4, m0 = cp["cortex-m4f"], cp["cortex-m0plus"]

    def own(r: dict) -> int:
        return r["flash_bytes"] - r["library_flash_bytes"]

    def ok(cond: bool) -> str:
        return "yes" if cond else "**no**"

    def over(r: dict, base: dict) -> float:  # max over max, or one call over one call if either lacks the max
        stat = "max" if per_action(r, "act", "max") and per_action(base, "act", "max") else "per_inference"
        return per_action(r, "act", stat) / per_action(base, "act", stat)

    (m4_text, m4_act), (m0q_text, m0_q), m0_text = worst(m4), worst(m0, "act_q"), worst(m0)[0]
    ll_text, llb_text = worst(ll)[0], worst(llb)[0]
    r4, r0, rll = over(m4, cpb["cortex-m4f"]), over(m0, cpb["cortex-m0plus"]), over(ll, llb)
    return ["| target (CartPole snn8-hdc, -Os unless noted; judged on the max where measured) | measured | limit "
            "| met |", "|---|---|---|---|",
            f"| Cortex-M4F instructions per action, float entry | {m4_text} | 200 | {ok(m4_act <= 200)} |",
            f"| Cortex-M0+ instructions per action, integer entry | {m0q_text} | 300 | {ok(m0_q <= 300)} |",
            f"| Cortex-M0+ float entry (soft-float scaling), reported | {m0_text} | - | - |",
            f"| flash, model code + tables (M4F / M0+) | {own(m4)} / {own(m0)} B | 512 B | "
            f"{ok(max(own(m4), own(m0)) <= 512)} |",
            f"| flash with the compiler's library routines (M4F / M0+: soft-float multiplication) | "
            f"{m4['flash_bytes']} / {m0['flash_bytes']} B | - | - |",
            f"| stack, M4F float entry / M0+ integer entry | {m4['stack_bytes_act']} / {m0['stack_bytes_q']} B "
            f"| 64 B | {ok(max(m4['stack_bytes_act'], m0['stack_bytes_q']) <= 64)} |",
            f"| stack, M0+ float entry (with the soft-float multiplication's frame) | {m0['stack_bytes_act']} B "
            f"| 64 B | {ok(m0['stack_bytes_act'] <= 64)} |",
            f"| instructions / mlp-fp32 export's, M0+ (soft float) | {r0:.3f} | 0.25 | {ok(r0 <= 0.25)} |",
            f"| instructions / mlp-fp32 export's, M4F | {r4:.3f} | 0.6 | {ok(r4 <= 0.6)} |",
            f"| LunarLander snn8 T=4 on M4F: instructions, against its mlp-fp32 export | "
            f"{ll_text} vs {llb_text} ({rll:.3f}), flash {ll['flash_bytes']:,} B "
            f"vs {llb['flash_bytes']:,} B | lower | {ok(rll < 1)} |"]


# An int8 MLP of the same shape on CMSIS-NN (arm_fully_connected_s8, ARM-software/CMSIS-NN
# commit 99f736a), instructions per action at -Os, integer entry, inputs uniform in +-1, the
# maximum over calls: issue 21's independent measurement, quoted as printed there (M4, M0+).
CMSIS_NN = {"CartPole-v1": ("4-10-2", 1059, 2202), "Acrobot-v1": ("6-64-3", 5597, 10895),
            "MountainCar-v0": ("2-24-24-3", 5052, 10646), "LunarLander-v3": ("8-64-64-4", 20719, 49288)}
# issue 21's limits, as fractions of those figures (M4, M0+); LunarLander snn8 T=4 at most
# 14,500 on the M4
CMSIS_LIMITS = {"snn8": (0.7, 0.5), "snn8-hdc": (0.35, 0.3)}
SPIKING = ("snn32", "snn8", "snn32-hdc", "snn8-hdc")


def against_int8() -> list[str]:
    """Every shipped spiking model of a control task against the int8 MLP a firmware engineer
    would deploy: CMSIS-NN's (issue 21's figures) for snn8 and snn8-hdc, and our own mlp-int8
    of the same shape on the same core, max over max and mean over mean (the same entry,
    act: both take the float observation)."""
    cores = [("cortex-m4f", "M4F"), ("cortex-m0plus", "M0+")]
    out = ["Against CMSIS-NN's int8 MLP of the same shape (what TensorFlow Lite Micro runs on a Cortex-M; "
           "its figures from an independent measurement with ARM-software/CMSIS-NN commit 99f736a, "
           "`arm_fully_connected_s8`, QEMU, -Os, the max over calls with inputs uniform in +-1), our integer "
           "entry act_q, mean / max over mcu's inputs. The limits are the project's targets, as fractions "
           "of CMSIS-NN's figures; met when our max is within them:", "",
           "| task (shape) | model | CMSIS-NN M4 / M0+ | ours M4F | ours M0+ | max / CMSIS-NN (M4F, M0+) "
           "| limit | met |", "|---|---|---|---|---|---|---|---|"]
    for task, (shape, c4, c0) in CMSIS_NN.items():
        for model in models_of(task):
            r = {t: find(task, Path(model).stem, t) for t, _ in cores}
            config = r["cortex-m4f"]["config"]
            if config not in CMSIS_LIMITS:
                continue
            l4, l0 = CMSIS_LIMITS[config]
            most = {t: per_action(r[t], "act_q", "max") for t, _ in cores}
            q4, q0 = most["cortex-m4f"] / c4, most["cortex-m0plus"] / c0
            met = q4 <= l4 and q0 <= l0
            limit = f"{l4} / {l0}"
            if task == "LunarLander-v3" and config == "snn8" and Path(model).stem == "snn8-T4":
                met, limit = met and most["cortex-m4f"] <= 14500, limit + ", M4 <= 14,500"
            out.append(f"| {task} ({shape}) | {Path(model).stem} | {c4:,} / {c0:,} | "
                       f"{per_action_cell(r['cortex-m4f'], 'act_q')} | {per_action_cell(r['cortex-m0plus'], 'act_q')} "
                       f"| {q4:.2f}, {q0:.2f} | {limit} | {'yes' if met else '**no**'} |")
    out += ["", "Against our own `mlp-int8` of the same shape on the same core (`act`, the float entry of "
            "both; mean / max): faster when both the mean and the max are lower.", "",
            "| task | model | core | ours act | mlp-int8 act | max / mlp-int8's | faster |",
            "|---|---|---|---|---|---|---|"]
    for task in CMSIS_NN:
        for t, name in cores:
            base = find(task, "mlp-int8", t)
            for model in models_of(task):
                r = find(task, Path(model).stem, t)
                if r["config"] not in SPIKING:
                    continue
                mean, most = per_action(r, "act", "mean"), per_action(r, "act", "max")
                bmean, bmost = per_action(base, "act", "mean"), per_action(base, "act", "max")
                faster = mean < bmean and most < bmost
                out.append(f"| {task} | {Path(model).stem} | {name} | {per_action_cell(r, 'act')} | "
                           f"{per_action_cell(base, 'act')} | {most / bmost:.2f} | {'yes' if faster else '**no**'} |")
    return out


# What decides the firmware a record measured, for records made before they carried its
# digest (firmware_sha256): the templates (the harness among them), the runtime, and the
# code that renders them (mcu.py's compiler flags have not changed since such records).
C_SOURCES = ("templates/c", "runtime", "hypersnn_codegen/codegen/render.py", "hypersnn_codegen/model/layers",
             "hypersnn_codegen/model/reference.py")


def c_changed_since(commit: str) -> bool:
    """Whether the sources of the generated C changed between commit and HEAD."""
    base = commit.removesuffix("-dirty")
    return subprocess.run(["git", "diff", "--quiet", base, "HEAD", "--", *C_SOURCES], cwd=ROOT).returncode != 0


@functools.cache
def firmware_digest(model: str, target: str) -> str:
    """The digest of the firmware sources today's code writes for the model on the target
    (targets.base.Firmware.sources_digest: model files, harness, startup, flags)."""
    from hypersnn_codegen.model.checkpoint import build_model, read
    from hypersnn_codegen.codegen.render import default_name
    from hypersnn_codegen.targets.registry import firmware

    return firmware(build_model(read(str(ROOT / model))), default_name(model), target).sources_digest()


def measured_at(task: str, target: str) -> str:
    """The commit a (task, target) record was measured at, and whether the firmware has
    changed since (then its figures are those of the older C): by the firmware digest each
    result carries, or, for records made before, by whether the C sources changed."""
    path = RESULTS / f"{SHIPPED_DIRS[task]}-{target}.json"
    record = json.loads(path.read_text()) if path.exists() else {}
    commit = record.get("provenance", {}).get("commit")
    if not commit:
        return f"{target}: commit not recorded"
    results = record["results"]
    if all("firmware_sha256" in r for r in results):
        changed = any(r["firmware_sha256"] != firmware_digest(r["model"], target) for r in results)
    else:
        changed = c_changed_since(commit)
    return f"{target}: {commit[:10]}" + (" (**the generated C has changed since: to be re-run**)" if changed else "")


def write_docs(tasks: list[str], targets: list[str], walls: dict) -> None:
    sections, total_inputs, total_mismatches, runs, stale_runs = [], 0, 0, 0, []
    for task in tasks:
        by_target = {t: load(task, t) for t in targets}
        by_target = {t: r for t, r in by_target.items() if r is not None}
        if not by_target:
            continue
        cmds = ["hypersnn-codegen " + " ".join(shlex.quote(a) for a in args)
                for t in by_target for args in commands_of(task, t)]
        rows = rows_of(task, by_target)
        for rs in by_target.values():
            for r in rs:
                total_inputs += sum(r["inputs"].values())
                total_mismatches += r["mismatches"]
                runs += 1
        wall = sum(r["wall_time_s"] for rs in by_target.values() for r in rs)
        cannot = [f"- Not built for {t}: `{m}`, because {why} (the header stops such a build with an `#error`, "
                  "and `mcu` refuses it)." for t in targets for m, why in excluded(task, t)]
        stale = [t for t in by_target if "to be re-run" in measured_at(task, t)]
        stale_runs.extend(f"{task} on {t}" for t in stale)
        sections += [f"## {task}", "", "```", *cmds, "```", "", *rows, "", *cannot, *([""] if cannot else []),
                     "Measured at: " + "; ".join(measured_at(task, t) for t in by_target) + ".", "",
                     f"({wall:.0f} s of checks and measurements in all.)", ""]
        print(f"\n{task}\n" + "\n".join(rows))
    machine = f"{platform.machine()}, {len(os.sched_getaffinity(0))} cores"
    summary = (f"{runs} model x target runs, {total_inputs:,} inputs compared with the reference, "
               f"{total_mismatches} mismatches.")
    cannot = [f"{Path(m).parent.name}/{Path(m).stem} on {t}" for task in tasks for t in targets
              for m, _ in excluded(task, t)]
    if cannot:
        summary += f" Not buildable, so not run: {', '.join(cannot)} (see its section)."
    missing = [f"{task} on {t}" if len(ms) == len(models_for(task, t)) else
               f"{task} {', '.join(Path(m).stem for m in ms)} on {t}"
               for task in tasks for t in targets for ms in [missing_models(task, t)] if ms]
    if not missing:
        summary += (" That is every shipped model on every target it can be built for." if cannot
                    else " That is every shipped model on every target.")
    else:
        summary += (" **Not run yet** (no results stored): " + "; ".join(missing) + ". Run `bench_mcu.py --tasks "
                    "TASK --targets TARGET [--per-model]` for them.")
    if stale_runs:
        summary += (" **Measured with an older generated C** (the templates, runtime or harness changed "
                    "since their commit; their figures are that C's): " + "; ".join(stale_runs) + ".")
    print("\n" + summary)
    template = (ROOT / "benchmarks" / "mcu.md.in").read_text()
    scaling = ROOT / "benchmarks" / "results" / "scaling.md"  # bench_scaling.py's table and sentences
    scaling_text = scaling.read_text().strip() if scaling.exists() else "(not measured yet: run bench_scaling.py)"
    record = json.loads((ROOT / "benchmarks/results/scaling.json").read_text()) if scaling.exists() else {}
    made = record.get("provenance", {}).get("commit")
    # the sources moved since: the curves are stale only where a run's firmware is not the same
    # today (bench_scaling.firmware_changed rebuilds the models and compares the digests)
    changed = []
    if made and c_changed_since(made):
        from bench_scaling import firmware_changed  # here: it registers its environment on import

        changed = firmware_changed(record)
    if changed:
        scaling_text = (f"**Measured at commit {made[:10]}; the generated C has changed since for {len(changed)} of "
                        f"{len(record['rows'])} runs: these curves show the older C and are to be re-run.**\n\n"
                        + scaling_text)
    text = (template.replace("@SCALING@", scaling_text).replace("@SUMMARY@", summary).replace("@ACCEPTANCE@", "\n".join(acceptance()))
            .replace("@INT8@", "\n".join(against_int8()))
            .replace("@TASKS@", "\n".join(sections).rstrip()).replace("@MACHINE@", machine))
    (ROOT / "docs" / "mcu.md").write_text(text)
    print("wrote docs/mcu.md")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--tasks", default=",".join(SHIPPED_DIRS))
    ap.add_argument("--targets", default=",".join(TARGETS))
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--docs-only", action="store_true", help="only rebuild the table and docs from the stored JSON")
    ap.add_argument("--per-model", action="store_true",
                    help="one mcu command per model, each with its own JSON under benchmarks/results/mcu/parts/; "
                         "models whose JSON exists are skipped, so an interrupted run resumes, and when a "
                         "task's parts are complete they are merged into results/mcu/TASK-TARGET.json "
                         "(delete that file to re-run its models; each command already runs one emulator "
                         "per core: use --jobs 1)")
    a = ap.parse_args()
    tasks, targets = a.tasks.split(","), a.targets.split(",")
    walls: dict = {}
    if a.per_model and not a.docs_only:
        PARTS.mkdir(parents=True, exist_ok=True)
        jobs = [(task, t, m) for task in tasks for t in targets
                if not (RESULTS / f"{SHIPPED_DIRS[task]}-{t}.json").exists() for m in missing_models(task, t)]
        with ThreadPoolExecutor(a.jobs) as pool:
            for job, wall in zip(jobs, pool.map(lambda j: run(part_args(*j)), jobs)):
                walls[job] = wall
        for task in tasks:
            for t in targets:
                if not (RESULTS / f"{SHIPPED_DIRS[task]}-{t}.json").exists():
                    merge_parts(task, t)
    elif not a.docs_only:
        RESULTS.mkdir(parents=True, exist_ok=True)
        # the slow ones first (AVR, LunarLander), so the two workers finish together
        jobs = sorted(((task, t) for task in tasks for t in targets),
                      key=lambda j: (j[1] != "avr", j[0] != "LunarLander-v3"))
        with ThreadPoolExecutor(a.jobs) as pool:
            for job, wall in zip(jobs, pool.map(lambda j: run(mcu_args(*j)), jobs)):
                walls[job] = wall
    write_docs(list(SHIPPED_DIRS), TARGETS, walls)


if __name__ == "__main__":
    main()
