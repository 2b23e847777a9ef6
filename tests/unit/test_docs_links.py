"""The documentation's references resolve, and no page copies another (docs/CONTRIBUTING.md, Documentation).

Read as text, nothing imported or run, so it belongs to the fast loop:
- every relative Markdown link in README.md, docs/ and benchmarks/README.md names a file or folder that
  exists, and its `#anchor` a heading of the page it points to (GitHub's heading ids);
- every `retarget_lab.a.b` name and every `src/...`, `conf/...`, `sweeps/...`, `benchmarks/...` path the pages
  give in backticks exists (a module, or a name a module defines), so a moved module cannot leave a stale page;
- every `docs/NAME.md` that the code, the scripts or the tests mention exists;
- no long sentence of prose stands in two pages: each topic lives on one page and the others link to it;
- the README's set-up commands are lines `.ci/run` runs, and its commands table names every console script;
- docs/architecture.md gives every module of the package its line.
"""

from __future__ import annotations

import re
from itertools import combinations
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PAGES = sorted([ROOT / "README.md", ROOT / "benchmarks" / "README.md", *(ROOT / "docs").rglob("*.md")])
SRC = ROOT / "src"

LINK = re.compile(r"(?<!!)\[[^\]]*\]\(([^)\s]+)\)|!\[[^\]]*\]\(([^)\s]+)\)")
CODE_SPAN = re.compile(r"`([^`\n]+)`")
DOTTED = re.compile(r"^retarget_lab(?:\.[A-Za-z_][A-Za-z0-9_]*)+$")
PATH = re.compile(r"^(?:src|conf|sweeps|benchmarks|scripts|notebooks)/[A-Za-z0-9_./-]*[A-Za-z0-9_]$")
DOCS_MENTION = re.compile(r"\bdocs/([a-z0-9_/]+\.md)\b")
# Dotted names in the docs that are not modules: file-format tags and the data packages pyproject maps conf/ to.
NOT_MODULES = {"retarget_lab.model", "retarget_lab.weights", "retarget_lab.conf", "retarget_lab.conf.sweeps"}
MIN_SENTENCE = 100  # characters: shorter shared phrases (a command, a link line) are not a copied topic


def prose_and_code(text: str) -> tuple[list[str], list[str]]:
    """The lines outside fenced code blocks, and the lines inside them."""
    prose, code, fenced = [], [], False
    for line in text.splitlines():
        if line.lstrip().startswith("```"):
            fenced = not fenced
            continue
        (code if fenced else prose).append(line)
    return prose, code


def slug(heading: str) -> str:
    """GitHub's id for a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = heading.strip().lower().replace("`", "")
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(page: Path) -> set[str]:
    prose, _ = prose_and_code(page.read_text())
    return {slug(line.lstrip("#")) for line in prose if re.match(r"^#{1,6} ", line)}


def links(page: Path) -> list[str]:
    prose, _ = prose_and_code(page.read_text())
    return [a or b for line in prose for a, b in LINK.findall(line)]


def relative(target: str) -> bool:
    return not re.match(r"^[a-z][a-z0-9+.-]*:", target)  # http:, https:, mailto:


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(page: Path) -> None:
    broken = []
    for target in filter(relative, links(page)):
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        if not dest.exists():
            broken.append(f"{target}: no such file")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            broken.append(f"{target}: no heading #{anchor} in {dest.relative_to(ROOT)}")
    assert not broken, f"{page.relative_to(ROOT)}: " + "; ".join(broken)


def module_defines(module: Path, name: str) -> bool:
    """Whether a module's text defines `name` at its top level (def, class, assignment or import)."""
    text = module.read_text()
    pattern = rf"^(?:def|class|async def) {name}\b|^{name}\s*[:=]|^from \S+ import .*\b{name}\b|^    {name},$"
    return re.search(pattern, text, flags=re.M) is not None


def resolves(dotted: str) -> bool:
    """`retarget_lab.a.b.name`: the longest prefix that is a module, then at most one name it defines."""
    parts = dotted.split(".")
    for n in range(len(parts), 0, -1):
        base = SRC.joinpath(*parts[:n])
        module = base / "__init__.py" if base.is_dir() else base.with_suffix(".py")
        if module.exists():
            rest = parts[n:]
            return not rest or (len(rest) == 1 and module_defines(module, rest[0]))
    return False


def placeholder(path: str) -> bool:
    """`sweeps/NAME.yaml`, `takes/*.c3d`: a pattern, not a file."""
    return "*" in path or re.search(r"[A-Z]{3,}", path) is not None


def path_exists(path: str) -> bool:
    """A file or folder of the checkout; a sweep may be named without its `.yaml` (`sweeps/ann_search`)."""
    return (ROOT / path).exists() or (ROOT / f"{path}.yaml").exists()


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_named_modules_and_paths_exist(page: Path) -> None:
    prose, _ = prose_and_code(page.read_text())
    spans = {s.strip() for line in prose for s in CODE_SPAN.findall(line)}
    words = {w.rstrip(".,;:()") for s in spans for w in re.split(r"[\s(),=]+", s)}
    missing = sorted(w for w in words if DOTTED.match(w) and w not in NOT_MODULES and not resolves(w))
    missing += sorted(w for w in words if PATH.match(w) and not placeholder(w) and not path_exists(w))
    assert not missing, f"{page.relative_to(ROOT)} names what does not exist: {', '.join(missing)}"


def test_docs_the_code_mentions_exist() -> None:
    folders = ("src", "scripts", "benchmarks", "tests", ".ci", "conf", "sweeps", "notebooks")
    files = [p for d in folders for p in (ROOT / d).rglob("*") if p.is_file() and "egg-info" not in str(p)]
    files = [p for p in files if p.suffix in (".py", ".sh", ".yaml", ".ipynb", "")]
    missing = {
        f"{p.relative_to(ROOT)}: docs/{m}"
        for p in files
        for m in DOCS_MENTION.findall(p.read_text(errors="ignore"))
        if not (ROOT / "docs" / m).exists()
    }
    assert not missing, "; ".join(sorted(missing))


def sentences(page: Path) -> set[str]:
    """The page's long prose sentences (outside code blocks and tables), white space folded: a copied
    paragraph shares them even after its copies drifted apart elsewhere."""
    prose, _ = prose_and_code(page.read_text())
    lines = ["" if line.lstrip().startswith(("|", "#")) else line for line in prose]
    blocks = [" ".join(block.split()) for block in "\n".join(lines).split("\n\n")]
    return {s for block in blocks for s in re.split(r"(?<=[.:;!?])\s+", block) if len(s) >= MIN_SENTENCE}


def test_no_page_copies_another() -> None:
    texts = {p: sentences(p) for p in PAGES}
    copies = [
        f"{a.relative_to(ROOT)} and {b.relative_to(ROOT)}: {shared[:80]}..."
        for a, b in combinations(PAGES, 2)
        for shared in sorted(texts[a] & texts[b])
    ]
    assert not copies, "the same sentence on two pages (keep it on one, link from the other): " + "; ".join(copies)


def readme_section(title: str) -> str:
    text = (ROOT / "README.md").read_text()
    start = text.index(f"\n## {title}\n")
    end = text.find("\n## ", start + 1)
    return text[start : end if end >= 0 else len(text)]


def test_readme_setup_is_what_ci_runs() -> None:
    """CI runs exactly the README's install and test commands (the project's rule), so they cannot drift."""
    _, code = prose_and_code(readme_section("Set up"))
    commands = [line.strip() for line in code if line.strip()]
    ci = {line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()}
    assert len(commands) >= 2, commands
    assert [c for c in commands if c not in ci] == []


def test_readme_lists_every_console_script() -> None:
    # Read as text (tomllib is Python 3.11+, the project supports 3.10): the `name = "module:function"` lines.
    section = (ROOT / "pyproject.toml").read_text().split("[project.scripts]")[1].split("\n[")[0]
    scripts = re.findall(r'^([\w-]+) = "', section, flags=re.M)
    assert "retarget-lab" in scripts, scripts
    table = readme_section("Commands")
    assert [name for name in scripts if f"`{name} " not in table and f"`{name}`" not in table] == []


def test_readme_links_every_docs_page() -> None:
    """The README's "Read next" is the map: a page no one links to is a page no one reads."""
    linked = {(ROOT / target.partition("#")[0]).resolve() for target in links(ROOT / "README.md") if relative(target)}
    assert sorted(p.name for p in (ROOT / "docs").glob("*.md") if p.resolve() not in linked) == []


def test_architecture_names_every_module() -> None:
    """A module added or moved gets its line in the module table (`pipeline/stabilise.py`, ...)."""
    text = (ROOT / "docs" / "architecture.md").read_text()
    package = SRC / "retarget_lab"
    modules = [p.relative_to(package).as_posix() for p in package.rglob("*.py") if p.name != "__init__.py"]
    assert modules
    assert sorted(m for m in modules if f"`{m}`" not in text) == []
    named = set(re.findall(r"`([a-z_]+/[a-z_]+\.py)`", text))
    assert sorted(m for m in named if not ((package / m).exists() or (SRC / m).exists())) == []


def test_the_checks_find_what_they_look_for(tmp_path: Path) -> None:
    """The helpers catch a broken link, a stale module and a copied sentence (so the tests above can fail)."""
    page = tmp_path / "a.md"
    para = "A sentence long enough to count as a topic of its own, " * 3 + "copied from one page to the other."
    page.write_text(f"# Title\n\n[x](missing.md) [y](#title) [z](#nowhere)\n\n{para}\n\n```\n# not a heading\n```\n")
    assert links(page) == ["missing.md", "#title", "#nowhere"]
    assert anchors(page) == {"title"}
    assert slug("No silent wrong result (issue 13)") == "no-silent-wrong-result-issue-13"
    assert slug("The ANN search through the sweeper (`benchmarks/ann_sweep.py`)").endswith("benchmarksann_sweeppy")
    assert resolves("retarget_lab.experiments.run.run_experiment")
    assert not resolves("retarget_lab.experiment.run_experiment")  # the module before the layout by role
    assert not resolves("retarget_lab.experiments.run.no_such_function")
    other = tmp_path / "b.md"
    other.write_text(f"# Other\n\n{para}\n")
    assert sentences(page) & sentences(other)


def corpus_sections() -> dict[str, list[dict]]:
    """The bad-input corpus's cases by its `# ---- kind` section comments."""
    import yaml

    text = (ROOT / "tests/bad_inputs/cases.yaml").read_text()
    parts = re.split(r"^# -{5,} *(.*)$", text, flags=re.M)
    return {parts[i].strip(): yaml.safe_load(parts[i + 1]) or [] for i in range(1, len(parts), 2)}


def test_the_corpus_table_counts_the_corpus() -> None:
    """docs/reliability.md's bad-input table and totals are the corpus's own counts, not typed ones."""
    page = (ROOT / "docs/reliability.md").read_text()
    sections = corpus_sections()
    table = dict(re.findall(r"^\| ([A-Za-z0-9 ]+?) \| (\d+) \|", page, flags=re.M))
    for kind, cases in sections.items():
        row = next((name for name in table if name.startswith(kind)), None)
        assert row is not None, f"reliability.md's corpus table has no row for {kind!r}"
        assert int(table[row]) == len(cases), f"{row}: the table says {table[row]}, the corpus holds {len(cases)}"
    everything = [case for cases in sections.values() for case in cases]
    assert f"the corpus: {len(everything)} broken inputs" in page
    assert f"{sum(1 for case in everything if case.get('loader'))} cases with a loader" in page
