"""The documentation: the generated references are current, the README stays a first screen and
names every command, and every relative link in README.md and docs/ leads somewhere."""

from __future__ import annotations

import importlib.machinery
import importlib.util
import re
from pathlib import Path

import pytest

from hgs_runtime.cli import build_parser

REPO = Path(__file__).resolve().parent.parent
README = REPO / "README.md"
DOCS = sorted((REPO / "docs").rglob("*.md"))
GEN_DOCS = REPO / "tools" / "gen_docs"
README_MAX_LINES = 200


def _gen_docs():
    """tools/gen_docs as a module (the tool is not part of the package, and has no .py suffix)."""
    loader = importlib.machinery.SourceFileLoader("gen_docs", str(GEN_DOCS))
    spec = importlib.util.spec_from_loader("gen_docs", loader)
    assert spec is not None
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    return module


def _subcommands() -> list[str]:
    parser = build_parser()
    (sub,) = [a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction"]
    return list(sub.choices)


@pytest.mark.parametrize("name", ["cli.md", "config.md"])
def test_the_generated_references_are_current(name):
    path = REPO / "docs" / "reference" / name
    texts = _gen_docs().outputs()
    assert path in texts
    assert path.exists() and path.read_text() == texts[path], f"{path.relative_to(REPO)} is stale: run tools/gen_docs"


def test_the_generated_references_do_not_depend_on_the_terminal(monkeypatch):
    gen = _gen_docs()
    monkeypatch.setenv("COLUMNS", "40")
    narrow = gen.cli_reference()
    monkeypatch.setenv("COLUMNS", "250")
    assert gen.cli_reference() == narrow


def test_the_config_reference_has_every_key_of_the_schema():
    gen = _gen_docs()
    text = (REPO / "docs" / "reference" / "config.md").read_text()
    for key, _, _ in gen.config_fields():
        assert f"| `{key.rsplit('.', 1)[-1]}` |" in text, key
    for internal in ("source", "base_dir", "given"):  # filled by the loader, not from YAML
        assert f"| `{internal}` |" not in text


def test_the_readme_is_a_first_screen():
    lines = README.read_text().splitlines()
    assert len(lines) <= README_MAX_LINES, f"README.md has {len(lines)} lines (at most {README_MAX_LINES})"


def test_the_readme_keeps_the_two_commands():
    text = README.read_text()
    assert "tools/setup && .venv/bin/hgs run" in text
    assert "\ntools/test " in text


def test_the_readme_table_names_every_command():
    rows = [line for line in README.read_text().splitlines() if line.startswith("| `hgs ")]
    named = {re.match(r"\| `hgs ([a-z-]+)", row).group(1) for row in rows}  # type: ignore[union-attr]
    missing = [c for c in _subcommands() if c not in named]
    assert not missing, f"README.md's commands table lacks: {', '.join(missing)}"


# ---------------------------------------------------------------------------
# links

LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


def _prose(text: str) -> str:
    """``text`` without fenced code blocks and code spans (a link there is not a link)."""
    text = re.sub(r"^```.*?^```", "", text, flags=re.M | re.S)
    return re.sub(r"`[^`\n]*`", "", text)


def _anchors(path: Path) -> set[str]:
    """The anchors of a Markdown file's headings, as GitHub makes them."""
    seen: dict[str, int] = {}
    out = set()
    for line in _prose_lines(path):
        m = re.match(r"^#{1,6}\s+(.*?)\s*#*\s*$", line)
        if not m:
            continue
        slug = re.sub(r"[^\w\- ]", "", m.group(1).replace("`", "").lower()).replace(" ", "-")
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        out.add(slug if n == 0 else f"{slug}-{n}")
    return out


def _prose_lines(path: Path) -> list[str]:
    return re.sub(r"^```.*?^```", "", path.read_text(), flags=re.M | re.S).splitlines()


def _links(path: Path) -> list[str]:
    return LINK.findall(_prose(path.read_text()))


@pytest.mark.parametrize("path", [README, *DOCS], ids=lambda p: str(p.relative_to(REPO)))
def test_every_relative_link_leads_to_a_file(path):
    broken = []
    for target in _links(path):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # https:, mailto: ...
            continue
        file_part, _, anchor = target.partition("#")
        dest = (path.parent / file_part).resolve() if file_part else path
        if not dest.exists():
            broken.append(f"{target} (no such file)")
        elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
            broken.append(f"{target} (no such heading)")
    assert not broken, f"{path.relative_to(REPO)}: " + "; ".join(broken)


def test_the_docs_are_linked_from_the_readme_or_another_doc():
    linked = set()
    for path in [README, *DOCS]:
        for target in _links(path):
            file_part = target.partition("#")[0]
            if file_part and not re.match(r"^[a-z][a-z0-9+.-]*:", target):
                linked.add((path.parent / file_part).resolve())
    orphans = [str(p.relative_to(REPO)) for p in DOCS if p.resolve() not in linked]
    assert not orphans, f"not linked from anywhere: {', '.join(orphans)}"
