"""A clone stands alone: no tracked file refers outside it, and every relative link resolves.

The project was written next to notes that are not part of it; a reference to them from a
product file is a dead end for anyone who has only the clone. The patterns are assembled at run
time so that this file does not match itself. Links: every relative target of a Markdown link
in the tracked .md files must be a tracked or present file, and a `#section` into a Markdown
file must name one of its headings (GitHub's anchor rule). Each check is also run on a small
tree made here with one fault, to show that it fails.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

TOP = Path(
    subprocess.run(
        ["git", "rev-parse", "--show-toplevel"],
        cwd=Path(__file__).resolve().parent,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
)

# Outside the clone: the sibling folder and the notes folder inside it.
OUTSIDE = ("../" + "shared", "shared" + "/design")

_FENCE = re.compile(r"^(```|~~~).*?^\1", re.M | re.S)
_CODE_SPAN = re.compile(r"`[^`\n]*`")
_LINK = re.compile(r"\[[^\]\n]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
_HEADING = re.compile(r"^#{1,6}\s+(.*?)\s*#*\s*$", re.M)


def tracked_files(top: Path) -> list[str]:
    out = subprocess.run(["git", "ls-files", "-z"], cwd=top, capture_output=True, check=True).stdout
    return [name for name in out.decode().split("\0") if name]


def outside_references(top: Path, names: list[str]) -> list[str]:
    """'path:line: text' for every line of a tracked text file that names a place outside."""
    hits: list[str] = []
    for name in names:
        path = top / name
        if not path.is_file():
            continue  # deleted in the work tree, not yet in the index
        data = path.read_bytes()
        if b"\0" in data:
            continue  # binary (an image): no references to read
        for number, line in enumerate(data.decode(errors="replace").splitlines(), start=1):
            if any(pattern in line for pattern in OUTSIDE):
                hits.append(f"{name}:{number}: {line.strip()}")
    return hits


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = _CODE_SPAN.sub(lambda m: m.group(0)[1:-1], heading).strip().lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(markdown: str) -> set[str]:
    body = _FENCE.sub("", markdown)
    seen: dict[str, int] = {}
    result: set[str] = set()
    for m in _HEADING.finditer(body):
        base = slug(m.group(1))
        n = seen.get(base, 0)
        seen[base] = n + 1
        result.add(base if n == 0 else f"{base}-{n}")
    return result


def broken_links(top: Path, name: str) -> list[str]:
    """'path: target (why)' for every relative link of one Markdown file that leads nowhere."""
    source = top / name
    body = _CODE_SPAN.sub("", _FENCE.sub("", source.read_text()))
    broken: list[str] = []
    for m in _LINK.finditer(body):
        target = m.group(1)
        if re.match(r"[a-z][a-z0-9+.-]*:", target):
            continue  # https:, mailto: ...: not a file of the clone
        file_part, _, anchor = target.partition("#")
        dest = (source.parent / file_part).resolve() if file_part else source.resolve()
        if not dest.is_relative_to(top.resolve()):
            broken.append(f"{name}: {target} (outside the clone)")
        elif not dest.exists():
            broken.append(f"{name}: {target} (no such file)")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest.read_text()):
            broken.append(f"{name}: {target} (no heading with that anchor)")
    return broken


def markdown_files(names: list[str]) -> list[str]:
    return [n for n in names if n.endswith(".md") and (TOP / n).is_file()]


def test_no_tracked_file_refers_outside_the_clone() -> None:
    hits = outside_references(TOP, tracked_files(TOP))
    assert not hits, "files that refer outside the clone:\n" + "\n".join(hits)


def test_every_relative_markdown_link_resolves() -> None:
    names = markdown_files(tracked_files(TOP))
    assert "README.md" in names
    assert any(n.startswith("docs/") for n in names), "docs/ holds no Markdown file"
    broken = [b for n in names for b in broken_links(TOP, n)]
    assert not broken, "broken links:\n" + "\n".join(broken)


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    subprocess.run(["git", "init", "-q"], cwd=tmp_path, check=True)
    subprocess.run(["git", "add", "."], cwd=tmp_path, check=True)
    return tmp_path


def test_the_reference_check_names_the_offending_file(tmp_path: Path) -> None:
    top = _tree(
        tmp_path,
        {
            "clean.c": "/* the model: docs/model.md */\n",
            "src/bad.h": "/* x\n * the model: " + OUTSIDE[0] + "/design/notes.md */\n",
        },
    )
    hits = outside_references(top, tracked_files(top))
    assert len(hits) == 1
    assert hits[0].startswith("src/bad.h:2: ")


def test_the_link_check_finds_each_kind_of_broken_link(tmp_path: Path) -> None:
    top = _tree(
        tmp_path,
        {
            "README.md": "# Top\n[ok](docs/a.md#the-model) [ok](#top) [web](https://x.org)\n"
            "`[not a link](nowhere.md)`\n```\n[not a link](nowhere.md)\n```\n"
            "[gone](docs/missing.md) [bad anchor](docs/a.md#nothing) [out](../x.md)\n",
            "docs/a.md": "# A\n## The model\ntext\n",
        },
    )
    broken = broken_links(top, "README.md")
    assert broken == [
        "README.md: docs/missing.md (no such file)",
        "README.md: docs/a.md#nothing (no heading with that anchor)",
        "README.md: ../x.md (outside the clone)",
    ]


def test_slugs_follow_the_github_rule() -> None:
    # Hand-made from GitHub's rendering: punctuation dropped, spaces to hyphens, case folded.
    assert slug("Forward dynamics, friction and forward kinematics") == (
        "forward-dynamics-friction-and-forward-kinematics"
    )
    assert slug("The reference model (`host/`)") == "the-reference-model-host"
    assert slug("`pm3r-ref simulate`") == "pm3r-ref-simulate"
    assert anchors("# A\n## A\n") == {"a", "a-1"}
