"""Machine files (JSON) beyond what JSON itself forbids (docs/input.md): a key given twice in
one object, nesting deeper than 16 levels, a number beyond a double and a file over 1 MB are
refused with the key's path and the reason, not the parser's tag; the machine's own files and
whitespace or key order as editors leave them are accepted."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from pm3r_hil.model.reference import Reference, ReferenceModelError

TOP = Path(__file__).resolve().parents[2]
DEFAULT = (TOP / "host" / "params" / "default.json").read_text()


def _with_twice(text: str, key: str, first: str, value: str) -> str:
    """The text with `"key": value,` inserted before the first `"key": first`."""
    needle = f'"{key}": {first}'
    assert needle in text
    return text.replace(needle, f'"{key}": {value}, {needle}', 1)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (_with_twice(DEFAULT, "mass", "8.0", "9.0"), "platform.mass: key given twice"),
        # The same value twice is refused too: the rule is about the file, not the values.
        (_with_twice(DEFAULT, "mass", "8.0", "8.0"), "platform.mass: key given twice"),
        ('{"chains": [{"a": 1, "a": 2}]}', "chains[0].a: key given twice"),
        (DEFAULT.replace('"mass": 8.0', '"mass": 1e999', 1), "number overflow parsing '1e999'"),
        ('{"a": ' + "[" * 40 + "]" * 40 + "}", "nested deeper than 16 levels"),
        ('{"a": 1,}', "not valid JSON: parse error at line 1"),
    ],
)
def test_refused_with_its_path(ref: Reference, text: str, message: str) -> None:
    with pytest.raises(ReferenceModelError, match=re.escape(message)) as info:
        ref.parse_params(text)
    assert "json.exception" not in str(info.value)


def test_a_file_over_a_megabyte_is_refused_unread(ref: Reference, tmp_path: Path) -> None:
    path = tmp_path / "big.json"
    path.write_text(DEFAULT + " " * 1_000_000)
    with pytest.raises(ReferenceModelError, match="more than the 1000000 a machine file may have"):
        ref.load_params(path)


def test_every_machine_of_the_repository_and_a_reformatted_one_are_accepted(
    ref: Reference, tmp_path: Path
) -> None:
    for path in sorted((TOP / "host" / "params").glob("*.json")):
        ref.load_params(path)
    # Another editor's layout: CRLF, a tab indent, keys sorted; the same machine.
    doc = json.loads(DEFAULT)
    other = tmp_path / "other.json"
    other.write_bytes(json.dumps(doc, indent="\t", sort_keys=True).replace("\n", "\r\n").encode())
    a, b = ref.load_params(TOP / "host" / "params" / "default.json"), ref.load_params(other)
    assert bytes(a) == bytes(b)
