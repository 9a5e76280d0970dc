"""The documents say what was measured: a generated document equals what its script makes
of the stored results now, the cheap figures equal what the code computes now, the paper
is quoted as printed, and every record under benchmarks/results/ says where it came from.

A failure here after a change to the code means: regenerate the document with the script
named in its first lines (e.g. `.venv/bin/python benchmarks/energy_report.py`)."""

from __future__ import annotations

import json
import re
import sys
from decimal import Decimal
from fractions import Fraction
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"
sys.path.insert(0, str(ROOT / "benchmarks"))

import energy_report  # noqa: E402
import reproduce_results  # noqa: E402
import robustness_report  # noqa: E402
import robustness_trained  # noqa: E402
from provenance import FIELDS, stamp  # noqa: E402
from shipped import CLASSIFIER_DIRS, TASK_DIRS, models_of  # noqa: E402

from hypersnn_codegen.evaluation.report import (PAPER_ENERGY_PRINTED, PAPER_HEADLINE, PAPER_HEADLINE_PRINTED,  # noqa: E402
                                     PAPER_TOTAL_PJ, markdown, printed_pj, public, report)

RECORDS = sorted(RESULTS.rglob("*.json"))


@pytest.fixture(autouse=True)
def at_root(monkeypatch):
    monkeypatch.chdir(ROOT)  # the records name models by their path from the repository root


def _block(text: str) -> str:
    return "\n".join(line.rstrip() for line in text.strip().splitlines())


# ----------------------------------------------------------------------------- the paper, as printed

def _printed(text: str) -> tuple[Fraction, int]:
    """'9.96%', '101.07 pJ', '0.6897 J': the number and its count of decimals."""
    number = re.match(r"[0-9.]+", text).group(0)
    return Fraction(number), -Decimal(number).as_tuple().exponent


def test_the_papers_totals_are_the_sums_of_its_printed_cells():
    assert PAPER_TOTAL_PJ["CartPole-v1"]["mlp-fp32"] == 232  # "157pJ" + "75pJ", not our 232.8
    assert PAPER_TOTAL_PJ["LunarLander-v3"]["mlp-fp32"] == Fraction("18114.8")  # its text: "18.1148 J"
    assert printed_pj("2.43fJ") == Fraction("0.00243") and printed_pj("1.952J") == 1952


@pytest.mark.parametrize("task", list(PAPER_HEADLINE_PRINTED))
def test_the_papers_text_agrees_with_its_table_cells(task):
    """The ratio and energies its text prints follow from its printed cells, rounded as printed."""
    said, totals = PAPER_HEADLINE_PRINTED[task], PAPER_TOTAL_PJ[task]
    unit = Fraction(1000) if task == "LunarLander-v3" else Fraction(1)  # LunarLander prints nJ as "J"
    checks = [("ratio", 100 * totals[PAPER_HEADLINE[task]] / totals["mlp-fp32"]),
              ("energy", totals[PAPER_HEADLINE[task]] / unit)]
    if "mlp_energy" in said:
        checks.append(("mlp_energy", totals["mlp-fp32"] / unit))
    for key, exact in checks:
        value, decimals = _printed(said[key])
        assert round(exact, decimals) == value, (task, key, said[key], float(exact))
    assert set(PAPER_ENERGY_PRINTED[task]) == set(totals)


# ----------------------------------------------------------------------------- provenance of the records

@pytest.mark.parametrize("path", RECORDS, ids=lambda p: str(p.relative_to(RESULTS)))
def test_every_record_says_where_it_came_from(path):
    prov = json.loads(path.read_text()).get("provenance")
    assert isinstance(prov, dict), "no provenance: stamp it (benchmarks/provenance.py)"
    assert set(FIELDS) <= set(prov)
    assert re.fullmatch(r"[0-9a-f]{40}(-dirty)?", prov["commit"])
    commands = prov["command"] if isinstance(prov["command"], list) else [prov["command"]]
    assert commands and all(isinstance(c, str) and c.startswith("hypersnn-codegen ") for c in commands)
    assert isinstance(prov["recorded"], str) and prov["recorded"]
    if prov["versions"] is None:  # only a record stamped afterwards may lack them, and it says so
        assert "afterwards from git log" in prov["recorded"]
    else:
        assert prov["versions"]["python"] and prov["versions"]["hypersnn-codegen"]


def test_stamp_adds_the_provenance_and_keeps_the_record(tmp_path):
    path = tmp_path / "record.json"
    path.write_text(json.dumps({"results": [1, 2]}))
    stamp(path, "hypersnn-codegen report m.pt --format json", "benchmarks/energy_report.py", tools=("gcc",))
    record = json.loads(path.read_text())
    assert record["results"] == [1, 2]
    prov = record["provenance"]
    assert re.fullmatch(r"[0-9a-f]{40}(-dirty)?", prov["commit"]) and prov["command"].endswith("--format json")
    assert prov["versions"]["torch"] and prov["versions"]["python"] and "gcc" in prov["versions"]


def test_results_hold_one_copy_of_each_record_and_no_cache():
    assert RECORDS, "no records found"
    assert not (RESULTS / "results.json").exists()  # it duplicated models/*.json
    # bench_mcu --per-model's parts of a run in progress (committed: it outlasts a session), never
    # beside the merged record of the same task and target, which removes them
    for part in (RESULTS / "mcu" / "parts").glob("*.json"):
        merged = [r for r in (RESULTS / "mcu").glob("*.json") if part.name.startswith(r.stem + "-")]
        assert not merged, (part.name, merged)
    assert not [p for p in RESULTS.rglob("*") if p.is_dir() and p.name == "parts" and p.parent.name != "mcu"]


# ----------------------------------------------------------------------------- energy: recomputed in seconds

@pytest.mark.parametrize("task", list(TASK_DIRS))
def test_energy_doc_worst_case_tables_are_what_report_prints_now(task):
    fresh = markdown(report(models_of(task)), details=False)
    body = _block("\n".join(fresh.strip().splitlines()[1:]))  # the doc drops the "Energy table:" line
    assert body in _block((ROOT / "docs" / "energy.md").read_text()), \
        "docs/energy.md is stale: .venv/bin/python benchmarks/energy_report.py"


@pytest.mark.parametrize("task", list(TASK_DIRS))
def test_energy_records_worst_case_is_what_report_computes_now(task):
    """The measured record's worst-case figures (and sizes) equal a fresh worst-case report;
    the measured rates themselves take minutes and are checked for consistency only."""
    stored = json.loads((RESULTS / "energy" / f"{TASK_DIRS[task]}.json").read_text())
    fresh = public(report(models_of(task)))
    assert [m["path"] for m in stored["models"]] == [m["path"] for m in fresh["models"]]
    for s, f in zip(stored["models"], fresh["models"]):
        for key in ("structure", "param_bytes", "table_bytes", "paper_total_energy_pj", "paper_energy_printed"):
            assert s[key] == f[key], (s["path"], key)
        assert s["worst_total_energy_pj"] == f["total_energy_pj"], s["path"]
        assert s["total_energy_pj"] <= s["worst_total_energy_pj"] * (1 + 1e-12), s["path"]
        for sl, fl in zip(s["layers"], f["layers"], strict=True):
            assert (sl["worst_ops"], sl["table_bytes"], sl["param_bytes"]) == \
                (fl["ops"], fl["table_bytes"], fl["param_bytes"]), (s["path"], sl["layer"])


def test_energy_doc_headline_and_sizes_are_what_the_script_makes_of_the_records():
    results = {task: json.loads((RESULTS / "energy" / f"{d}.json").read_text()) for task, d in TASK_DIRS.items()}
    doc = _block((ROOT / "docs" / "energy.md").read_text())
    assert _block("\n".join(energy_report.headline(results))) in doc
    assert _block("\n".join(energy_report.sizes(results))) in doc


def test_classification_report_record_is_what_report_computes_now():
    stored = json.loads((RESULTS / "classification" / "report.json").read_text())
    stored.pop("provenance")
    paths = [m["path"] for m in stored["models"]]
    assert paths == models_of(next(iter(CLASSIFIER_DIRS)))
    assert public(report(paths)) == stored


def test_readme_cartpole_cost_table_is_what_report_prints_now():
    paths = [f"examples/cartpole/{s}.pt" for s in ("mlp-fp32", "snn8", "snn8-hdc")]
    fresh = markdown(report(paths), details=False).split("### Model size")[0]
    table = _block("\n".join(line for line in fresh.splitlines() if line.startswith("|")))
    assert table in _block((ROOT / "README.md").read_text())


# ----------------------------------------------------------------------------- pages generated from stored results

def _machine(text: str, pattern: str) -> str:
    return re.search(pattern, text).group(1)


def test_robustness_pages_are_what_the_script_makes_of_the_stored_sweeps():
    doc = (ROOT / "docs" / "robustness.md").read_text()
    machine = _machine(doc, r"one\s+task at a time, on (.+?)\. The JSON")
    for path, text in robustness_report.write_docs(machine=machine, write=False).items():
        assert text == path.read_text(), f"{path.relative_to(ROOT)} is stale: benchmarks/robustness_report.py --docs-only"


def test_tried_variants_tables_are_what_the_script_makes_of_their_records():
    tried = sorted(p.parent for p in (ROOT / "benchmarks" / "sweeps" / "tried").glob("*/record.json"))
    assert tried, "no tried variant has a record (benchmarks/robustness_trained.py --tried DIR)"
    for path in tried:
        rel = path.relative_to(ROOT)
        assert robustness_trained.tried_tables(path) == (path / "tables.md").read_text(), \
            f"{rel}/tables.md is stale: benchmarks/robustness_trained.py --tried {rel} --docs-only"


def test_trained_robustness_verdicts_follow_the_seed_intervals():
    """benchmarks/robustness_trained.py: better only when the 95% interval of the per-seed
    difference to the equally trained MLP lies above 0, worse below, else a tie; the clean
    and the noise-aware MLP are separate baselines."""
    def model(config, noise, seed, reward):
        return {"config": config, "train_noise": noise, "seed": seed, "reward": {"gaussian": {"0": reward, "0.1": reward}}}

    record = {"task": "CartPole-v1", "models": [
        *(model("mlp-fp32", "", s, 100.0 + s) for s in range(3)),
        *(model("snn8-hdc", "", s, 120.0 + s + 0.5 * (s == 1)) for s in range(3)),  # +20 every seed: better
        *(model("mlp-fp32", "gaussian:0.05", s, 300.0) for s in range(3)),
        *(model("snn8-hdc", "gaussian:0.05", s, 300.0 + (-40, 50, -5)[s]) for s in range(3))]}  # spread: a tie
    clean = robustness_trained.compare(record, "snn8-hdc", "", "gaussian")
    assert clean["verdict"] == "better" and abs(clean["mean"] - 20.1667) < 1e-3 and clean["seeds"] == 3
    noisy = robustness_trained.compare(record, "snn8-hdc", "gaussian:0.05", None)
    assert noisy["verdict"] == "tie" and abs(noisy["mean"] - 5 / 3) < 1e-9
    worse = dict(record, models=[dict(m, reward={"gaussian": {"0": -m["reward"]["gaussian"]["0"]}}) for m in record["models"]])
    assert robustness_trained.compare(worse, "snn8-hdc", "", "gaussian")["verdict"] == "worse"


def test_noise_aware_training_is_compared_with_clean_training_of_the_same_seed():
    """The training-effect table: the noise-aware model minus the clean-trained one of the
    same configuration and seed (one teacher), a verdict only when the interval excludes 0."""
    def model(config, noise, seed, reward):
        return {"config": config, "train_noise": noise, "seed": seed, "reward": {"gaussian": {"0": reward}}}

    record = {"task": "CartPole-v1", "models": [
        *(model("mlp-fp32", "", s, 100.0 + 50 * s) for s in range(3)),
        *(model("mlp-fp32", "gaussian:0.05", s, 90.0 + 50 * s + 0.5 * (s == 1)) for s in range(3)),
        *(model("snn8-hdc", "", s, 100.0) for s in range(3)),
        *(model("snn8-hdc", "gaussian:0.05", s, 100.0 + (-40, 50, -5)[s]) for s in range(3))]}
    # seeds far apart (100 / 150 / 200) but each seed 10 lower with noise: paired, that is worse
    lower = robustness_trained.training_effect(record, "mlp-fp32", "gaussian")
    assert lower["verdict"] == "worse" and abs(lower["mean"] + 9.8333) < 1e-3 and lower["seeds"] == 3
    assert robustness_trained.training_effect(record, "snn8-hdc", None)["verdict"] == "tie"
    record["models"] = [dict(m, episodes=100, commit="c0ffee", verify_mismatches=None) for m in record["models"]]
    lines = robustness_trained.task_lines(dict(record, provenance={"command": ["hypersnn-codegen sweep G --out D"]}))
    assert any(line.startswith("| mlp-fp32 | -9.8 +- ") and line.endswith(" worse |") for line in lines)


def test_results_pages_are_what_the_script_makes_of_the_records():
    doc = (ROOT / "docs" / "results.md").read_text()
    machine = _machine(doc, r"Machine: (.+)\.\n")
    texts = reproduce_results.write_docs(reproduce_results.collect(), machine=machine, write=False)
    for path, text in texts.items():
        assert text == path.read_text(), f"{path.relative_to(ROOT)} is stale: benchmarks/reproduce_results.py --docs-only"


def test_readme_rewards_and_mlp_gaps_are_the_records():
    readme = (ROOT / "README.md").read_text()
    records = reproduce_results.collect()
    ours = {f"{e['reward_mean']:.2f} ± {e['reward_std']:.2f}" for e in records.values()}
    table = readme.split("| task (cap) |")[1].split("\n\n")[0]
    quoted = re.findall(r"-?\d+\.\d\d ± \d+\.\d\d", table)
    assert quoted and set(quoted) <= ours
    rows = [line.split(" | ") for line in table.splitlines()[2:]]
    for (task, mine, paper), row in zip(reproduce_results.mlp_vs_paper(records), rows, strict=True):
        assert row[0].startswith("| " + task.split("-")[0]) and row[3] == f"{paper:g}", row  # the paper's MLP
        if mine != paper:
            assert f"{task.split('-')[0]} {100 * (mine - paper) / abs(paper):+.1f}%" in readme


# ----------------------------------------------------------------------------- user text

USER_TEXT = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), ROOT / "benchmarks" / "README.md",
             *sorted((ROOT / "benchmarks").glob("*.md.in")), *sorted((ROOT / "examples").glob("*/README.md"))]


@pytest.mark.parametrize("path", USER_TEXT, ids=lambda p: str(p.relative_to(ROOT)))
def test_user_text_has_no_development_leftovers(path):
    """The paper is cited by its title, not by a path outside the repository; no "the issue"."""
    text = path.read_text()
    for pattern in (r"shared/", r"\.\./shared", r"\bthe issue\b", r"\bissue \d+", r"\bissue's\b"):
        assert not re.search(pattern, text, re.IGNORECASE), (path.name, pattern)


# A path as docs/development.md writes one: a file or folder of the repository, or of the
# package (`commands/cli.py` is hypersnn_codegen/commands/cli.py).
_DEV_PATH = re.compile(r"`([A-Za-z_][\w.\-]*(?:/[\w.\-]+)+/?)`")


def test_development_guide_names_only_files_that_exist():
    """docs/development.md says which files to touch; each must be there, so that a move
    or a rename that forgets the guide fails here."""
    text = (ROOT / "docs" / "development.md").read_text()
    named = {m.group(1) for m in _DEV_PATH.finditer(text)}
    assert len(named) > 20, named
    missing = [p for p in sorted(named)
               if not any((base / p.rstrip("/")).exists() for base in (ROOT, ROOT / "hypersnn_codegen"))]
    assert not missing, f"docs/development.md names files that do not exist: {missing}"


def test_development_guide_lists_every_layer_kind_and_command():
    from hypersnn_codegen.commands.cli import COMMANDS
    from hypersnn_codegen.model.layers import KINDS

    text = (ROOT / "docs" / "development.md").read_text()
    for kind in KINDS:
        module = kind.__module__.replace(".", "/") + ".py"
        assert (ROOT / module).exists()
    # the guide explains the registries by name: a new one needs no new section
    for registry in ("KINDS", "COMMANDS", "TARGETS", "CONFIGS", "TASKS"):
        assert registry in text, registry
    assert COMMANDS and KINDS
