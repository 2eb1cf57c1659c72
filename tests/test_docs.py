"""The README and docs/ point at things that exist, their examples run, and their figures are the JSON's.

Each figure the README or docs/results.md quotes is listed once below with the result file and key it comes
from; a re-run benchmark that changes a figure fails here until the text says the new number.
"""

import json
import os
import re
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
RESULTS = ROOT / "benchmarks" / "results"
# Paths in the text that name a file of the repository start with one of its top-level folders.
TOP = ("fe_envs", "agents", "benchmarks", "scripts", "examples", "tests", "requirements", "docs")
PATH = re.compile(r"(?<![\w./~-])((?:" + "|".join(TOP) + r")/[\w./{},-]*[\w/}])")
MODULE = re.compile(r"python -m (benchmarks(?:\.[a-z_]+)+)")  # NAME and the like are placeholders
LINK = re.compile(r"\]\(([^)\s]+)\)")


def text(path: Path) -> str:
    return path.read_text()


def expand(path: str) -> list[str]:
    """``a/b.{json,png}`` → ``a/b.json``, ``a/b.png`` (the docs' shorthand for a benchmark's outputs)."""
    match = re.search(r"\{([^{}]*)\}", path)
    if match is None:
        return [path]
    return [
        variant
        for option in match.group(1).split(",")
        for variant in expand(path[: match.start()] + option + path[match.end() :])
    ]


def named_paths(source: str) -> set[str]:
    return {p for raw in PATH.findall(source) for p in expand(raw) if "<" not in p and "*" not in p}


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_relative_links_resolve(doc):
    missing = []
    for target in LINK.findall(text(doc)):
        if re.match(r"[a-z]+:", target) or target.startswith("#"):
            continue  # a web address or an anchor on the same page
        if not (doc.parent / target.split("#", 1)[0]).exists():
            missing.append(target)
    assert not missing, f"{doc.name} links to files that do not exist: {missing}"


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_named_repository_files_and_modules_exist(doc):
    source = text(doc)
    missing = sorted(p for p in named_paths(source) if not (ROOT / p).exists())
    for module in MODULE.findall(source):
        base = ROOT / module.replace(".", "/")
        if not (base.with_suffix(".py").exists() or (base / "__main__.py").exists()):
            missing.append(f"python -m {module}")
    assert not missing, f"{doc.name} names what is not in the repository: {missing}"


def test_the_path_finder_finds_paths():
    # The two tests above pass vacuously if the patterns find nothing.
    found = named_paths("see `fe_envs/assets/tag/README.md` and benchmarks/results/sysid.{json,png}.")
    assert found == {
        "fe_envs/assets/tag/README.md",
        "benchmarks/results/sysid.json",
        "benchmarks/results/sysid.png",
    }
    assert MODULE.findall("run `python -m benchmarks.sysid --scale tiny`") == ["benchmarks.sysid"]
    assert not (ROOT / "fe_envs/assets/tag/absent.md").exists()


OUTSIDE = ("upstream-facts", "issue tracker", "shared/reference")


def test_no_doc_points_outside_the_repository():
    for doc in DOCS:
        for phrase in OUTSIDE:
            assert phrase not in text(doc), (doc.name, phrase)


def test_no_source_file_points_outside_the_repository():
    folders = ("agents", "fe_envs", "benchmarks", "scripts", "examples", "tests")
    files = [f for d in folders for f in (ROOT / d).rglob("*") if f.suffix in {".py", ".md", ".sh", ".toml"}]
    files = [f for f in files if "results" not in f.relative_to(ROOT).parts and f != Path(__file__)]
    assert len(files) > 100  # the walk found the sources
    offending = [(str(f.relative_to(ROOT)), p) for f in files for p in OUTSIDE if p in f.read_text()]
    assert not offending, offending


def result(name: str) -> dict:
    return json.loads((RESULTS / name).read_text())


def minus(value: str) -> str:
    return value.replace("-", "−")  # the docs write a typographic minus


def sysid_time_ratio(a: str, b: str) -> float:
    models = result("sysid.json")["models"]
    return models[a]["time_ratio_to_mlp"]["median"] / models[b]["time_ratio_to_mlp"]["median"]


def pacman_success(variant: str, split: str) -> float:
    return result("pacman.json")["variants"][variant]["final"][split]["success_rate_summary"]["median"]


def tag_return(variant: str, split: str) -> float:
    return result("tag.json")["variants"][variant]["final"][split]["return_summary"]["median"]


def tag_test_return(variant: str) -> float:
    return tag_return(variant, "test")


def tag_held_out_difference(x: str, y: str) -> float:
    """The paired IQM difference x − y on held-out runners, from tag.json's intervals."""
    rows = result("tag.json")["intervals"]["paired"]
    return next(r["difference"] for r in rows if (r["x"], r["y"], r["split"]) == (x, y, "test"))


# (document, the text as written with {} for the figure, the figure from the JSON, its format)
def tag_context_ms(name: str) -> float:
    return 1e3 * result("tag_context_cost.json")["results"][name]["cpu_s"]


FIGURES: list[tuple[str, str, Callable[[], float], str]] = [
    (
        "README.md",
        "every reset, {}× cheaper to encode at 10,000",
        lambda: result("tag_context_cost.json")["fixed_speedup_10000"],
        ".1f",
    ),
    (
        "docs/results.md",
        "10,000 examples\n  costs {} ms of CPU",
        lambda: tag_context_ms("fe_10000_fixed"),
        ".2f",
    ),
    (
        "docs/results.md",
        "({}× less), an agent step",
        lambda: result("tag_context_cost.json")["fixed_speedup_10000"],
        ".1f",
    ),
    (
        "docs/tag.md",
        "instead of the networks at 10,000 points, {} ms of CPU",
        lambda: tag_context_ms("fe_10000_fixed"),
        ".2f",
    ),
    ("README.md", "intervals): FE − none\n{} [", lambda: tag_held_out_difference("fe", "none"), "+.2f"),
    ("README.md", "λ-0.1 FE − none {} [", lambda: tag_held_out_difference("fe_lambda", "none"), "+.2f"),
    (
        "README.md",
        "transformer − λ-0.1 FE {} [",
        lambda: tag_held_out_difference("transformer", "fe_lambda"),
        "+.2f",
    ),
    (
        "README.md",
        "the paper's function encoder (inner product) has {}×",
        lambda: result("sysid.json")["ratios"]["fe_inner_product_to_transformer"],
        ".2f",
    ),
    (
        "README.md",
        "later method) has {}× at",
        lambda: result("sysid.json")["ratios"]["fe_least_squares_to_transformer"],
        ".2f",
    ),
    (
        "README.md",
        "at {}× its cost per step",
        lambda: sysid_time_ratio("fe_least_squares", "transformer"),
        ".2f",
    ),
    ("README.md", "against held-out runners ({} vs one-hot", lambda: tag_test_return("fe"), ".2f"),
    ("README.md", "vs one-hot {}, none", lambda: tag_test_return("oracle"), ".2f"),
    ("README.md", ", none {})", lambda: tag_test_return("none"), ".2f"),
    ("README.md", "lifts it to {} on held-out runners", lambda: tag_test_return("fe_lambda"), ".2f"),
    ("README.md", "({} on training ones)", lambda: tag_return("fe_lambda", "train"), ".2f"),
    ("README.md", "is the best on both ({} /", lambda: tag_return("transformer", "train"), ".2f"),
    (
        "README.md",
        " / {}).\nPaired over the 24 held-out runners",
        lambda: tag_test_return("transformer"),
        ".2f",
    ),
    (
        "README.md",
        "DQN + FE reaches {} success on training goals",
        lambda: pacman_success("fe", "train"),
        ".2f",
    ),
    ("README.md", "and {} on held-out goals", lambda: pacman_success("fe", "test"), ".2f"),
    ("README.md", "(DQN + HER, which sees the goal: {} /", lambda: pacman_success("her", "train"), ".2f"),
    ("README.md", "/ {}; the paper: 0.92", lambda: pacman_success("her", "test"), ".2f"),
    (
        "docs/results.md",
        "| FE (inner product) / transformer MSE | 0.80 (−19.7 %) | **{}**",
        lambda: result("sysid.json")["ratios"]["fe_inner_product_to_transformer"],
        ".2f",
    ),
    (
        "docs/results.md",
        "| FE (least squares) / transformer MSE | – (later work) | **{}** |",
        lambda: result("sysid.json")["ratios"]["fe_least_squares_to_transformer"],
        ".2f",
    ),
    (
        "docs/results.md",
        "| {}× (",
        lambda: result("env_speed.json")["fe/HalfCheetahHiP-v0"]["steps_ratio"],
        ".3f",
    ),
    (
        "docs/results.md",
        " ({}× with sampled dynamics",
        lambda: result("env_speed.json")["fe/HalfCheetahHiP-v0"]["steps_ratio_sampled_dynamics"],
        ".3f",
    ),
    (
        "docs/results.md",
        "reset with new dynamics | {} ms |",
        lambda: result("env_speed.json")["fe/HalfCheetahHiP-v0"]["reset_new_dynamics_ms"],
        ".2f",
    ),
    (
        "docs/results.md",
        "| {}× (10,000 examples per reset)",
        lambda: result("env_speed.json")["fe/TagPO-v0"]["ratio"],
        ".1f",
    ),
    (
        "docs/results.md",
        "| pixels {}×, RAM",
        lambda: result("env_speed.json")["fe/MsPacmanGoal-v0"]["pixels"]["ratio"],
        ".2f",
    ),
    (
        "docs/results.md",
        ", RAM {}× |",
        lambda: result("env_speed.json")["fe/MsPacmanGoal-v0"]["ram"]["ratio"],
        ".2f",
    ),
    (
        "docs/results.md",
        "episodes/s ÷ bare env | {}× |",
        lambda: result("wrapper_overhead.json")["throughput_ratio_to_bare"]["examples N=100"],
        ".2f",
    ),
]


@pytest.mark.parametrize(
    ("doc", "template", "value", "spec"), FIGURES, ids=lambda v: v if isinstance(v, str) else ""
)
def test_quoted_figures_match_their_results(doc, template, value, spec):
    expected = template.format(minus(format(value(), spec)))
    assert expected in text(ROOT / doc), f"{doc} should say {expected!r} (from benchmarks/results/)"


FAMILY_PAGES = [ROOT / "docs" / name for name in ("half_cheetah.md", "tag.md", "ms_pacman.md")]
EXAMPLES = [
    pytest.param(block, id=f"{page.stem}-{i}")
    for page in FAMILY_PAGES
    for i, block in enumerate(re.findall(r"```python\n(.*?)```", text(page), flags=re.S))
]


def test_every_family_page_exists_has_an_example_and_the_readme_links_it():
    readme = text(ROOT / "README.md")
    for page in FAMILY_PAGES:
        assert "```python" in text(page), page.name
        assert f"](docs/{page.name})" in readme, page.name


@pytest.mark.parametrize("block", EXAMPLES)
def test_family_page_examples_run(block, tmp_path):
    completed = subprocess.run(
        [sys.executable, "-c", block], cwd=tmp_path, capture_output=True, text=True, timeout=300
    )
    assert completed.returncode == 0, f"{block}\n{completed.stderr[-3000:]}"
    assert set(os.listdir(tmp_path)) <= {"MUJOCO_LOG.TXT"}, os.listdir(tmp_path)
