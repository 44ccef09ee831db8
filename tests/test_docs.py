"""The README and docs/: every relative link resolves (file and #anchor), and every `clothflat` command the
README shows exists (its `--help` exits 0)."""

import argparse
import contextlib
import io
import re
from pathlib import Path

import pytest

from clothflat.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
FENCE = re.compile(r"^```.*?^```", re.S | re.M)
CODE_SPAN = re.compile(r"`([^`\n]+)`")


def anchors(page: Path) -> set[str]:
    """GitHub's anchors of the page's headings: lower case, punctuation dropped, spaces as hyphens."""
    headings = re.findall(r"^#+ (.+)$", FENCE.sub("", page.read_text()), re.M)
    return {re.sub(r"[^\w\- ]", "", h.strip().lower()).replace(" ", "-") for h in headings}


def relative_links(page: Path) -> list[str]:
    return [url for url in LINK.findall(FENCE.sub("", page.read_text())) if not re.match(r"[a-z]+:", url)]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_resolves(page):
    broken = []
    for url in relative_links(page):
        path, _, anchor = url.partition("#")
        target = (page.parent / path).resolve() if path else page
        if not target.exists():
            broken.append(url)
        elif anchor and target.suffix == ".md" and anchor not in anchors(target):
            broken.append(url)
    assert not broken, f"{page.name}: broken links {broken}"


def subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    """The parser's subcommands by name (none for a command without them)."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def readme_commands() -> set[tuple[str, ...]]:
    """Each `clothflat SUB [SUBSUB]` that the README's code blocks and code spans show."""
    text = (ROOT / "README.md").read_text()
    code = "\n".join(FENCE.findall(text) + CODE_SPAN.findall(text))
    commands = set()
    for line in re.findall(r"(?:^|\s)clothflat ([^\n#]*)", code):
        words = line.split()
        if not words or not re.fullmatch(r"[a-z][a-z-]*", words[0]):
            continue  # `clothflat --help`, `clothflat <subcommand>`
        command = (words[0],)
        nested = subcommands(subcommands(build_parser()).get(words[0], argparse.ArgumentParser()))
        if nested and len(words) > 1:
            command += (words[1],)
        commands.add(command)
    return commands


def test_the_readme_shows_commands():
    assert {("generate",), ("train",), ("eval",), ("view",), ("dataset", "push"), ("dataset", "pull")} <= readme_commands()


@pytest.mark.parametrize("command", sorted(readme_commands()), ids=" ".join)
def test_every_readme_command_exists(command):
    with contextlib.redirect_stdout(io.StringIO()), pytest.raises(SystemExit) as exit_:
        main([*command, "--help"])
    assert exit_.value.code == 0, f"clothflat {' '.join(command)} --help exited {exit_.value.code}"


def test_top_level_help_points_to_the_docs():
    assert "docs/README.md" in build_parser().format_help()
