"""The README's two quick-start commands stay true to CI; the README stays short and its links, and the docs', resolve."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
MAX_README_LINES = 250
#: A Markdown inline link or image: [text](target) or ![alt](target).
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")


def _ci_commands() -> list[str]:
    lines = (ROOT / ".ci" / "run").read_text().splitlines()
    return [ln.strip() for ln in lines if ln and not ln.startswith(("#", "set ", "cd "))]


def _readme_test_command() -> str:
    readme = README.read_text()
    section = readme.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    [command] = [c for c in re.findall(r"^    (python3 .+)$", section, flags=re.M) if "pytest" in c]
    return command


def test_ci_runs_the_readme_test_command() -> None:
    """The README's test command is a line of .ci/run, verbatim, and the slow tests run after it."""
    commands = _ci_commands()
    readme_command = _readme_test_command()
    assert readme_command in commands, commands
    assert readme_command.endswith("-m pytest")  # no marker: the default selection, the fast suite
    after = commands[commands.index(readme_command) + 1:]
    assert ".venv/bin/python -m pytest -m slow" in after, commands


def test_readme_quick_start_has_exactly_two_commands() -> None:
    readme = README.read_text()
    section = readme.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    commands = re.findall(r"^    (python3 .+)$", section, flags=re.M)
    assert len(commands) == 2, commands
    assert any("autopilot " in c for c in commands)
    assert any("pytest" in c for c in commands)


def test_readme_is_under_250_lines() -> None:
    lines = README.read_text().splitlines()
    assert len(lines) < MAX_README_LINES, f"README.md has {len(lines)} lines, allowed: < {MAX_README_LINES}"


def _code_free(text: str) -> str:
    """The text without fenced code blocks, indented code blocks and inline code (no links live there)."""
    text = re.sub(r"^```.*?^```", "", text, flags=re.M | re.S)
    text = re.sub(r"^(?: {4}|\t).*$", "", text, flags=re.M)
    return re.sub(r"`[^`\n]*`", "", text)


def _relative_links(page: Path) -> list[str]:
    targets = LINK.findall(_code_free(page.read_text()))
    return [t for t in targets if not re.match(r"^[a-z][a-z0-9+.-]*:", t, flags=re.I) and not t.startswith("#")]


def test_link_finder_sees_relative_links_only() -> None:
    page = "See [a](docs/a.md), [b](b.md#part), ![c](img/c.png), [w](https://rerun.io), [s](#here), `[x](no.md)`.\n"
    targets = [t for t in LINK.findall(_code_free(page)) if not re.match(r"^[a-z][a-z0-9+.-]*:", t) and t[0] != "#"]
    assert targets == ["docs/a.md", "b.md#part", "img/c.png"]


def test_every_relative_link_of_the_readme_and_docs_exists() -> None:
    pages = [README, *sorted(DOCS.glob("*.md"))]
    assert len(pages) > 1, "no docs/*.md found"
    broken = []
    checked = 0
    for page in pages:
        for target in _relative_links(page):
            path = (page.parent / target.split("#", 1)[0]).resolve()
            checked += 1
            if not path.exists():
                broken.append(f"{page.relative_to(ROOT)}: {target}")
    assert checked > 0, "no relative links found: the link pattern is broken"
    assert not broken, "links to missing files:\n" + "\n".join(broken)
