"""Every frame of the DBC, Python -> C -> Python: cantools encodes, the generated C
(build/gen/protocol/pm3r_can.c, what the drives link; make writes it from the DBC) unpacks,
decodes each signal to its physical value and packs again; Python checks the C's values and
bytes.

The generated C holds node 1's functions only: node 2's and 3's frames (Status_2, ...) go
through them here as they do in the drives, checked against cantools' encoding of the node's
own message in the DBC.

The C program is written here from the DBC (one case per message, every signal) and compiled
with the project's warnings (CWARN). It reads lines `ID HEX` and answers `HEX name=value ...`,
values printed with %.17g so that they survive the trip exactly. Test values per message:
every signal at its minimum, at its maximum, at zero where in range, each named choice, and
random raw values in range (seeded), so that all bits of every field are exercised.
"""

from __future__ import annotations

import random
import shutil
import subprocess
from pathlib import Path

import pytest
from cantools.database.can import Message, Signal
from cantools.database.can.c_source import camel_to_snake_case

from pm3r_hil.can.protocol import Protocol

TOP = Path(__file__).resolve().parents[2]
GEN = TOP / "build" / "gen" / "protocol"
# The Makefile's CWARN.
CWARN = [
    "-std=c11",
    "-Wall",
    "-Wextra",
    "-Wconversion",
    "-Wshadow",
    "-Wdouble-promotion",
    "-Werror",
]
PREFIX = "pm3r_can"
RANDOM_SETS = 25

pytestmark = pytest.mark.skipif(
    shutil.which("cc") is None or not (GEN / "pm3r_can.c").is_file(),
    reason="no C compiler, or the generated protocol C is missing",
)


def _c_type(sig: Signal) -> str:
    width = next(w for w in (8, 16, 32, 64) if sig.length <= w)
    return f"{'int' if sig.is_signed else 'uint'}{width}_t"


def c_message(name: str) -> str:
    """The generated C's message for a DBC message: node 1's for every node (Status_3 ->
    status_1), the message itself for a broadcast one."""
    stem, _, node = name.rpartition("_")
    return camel_to_snake_case(f"{stem}_1" if stem and node in ("2", "3") else name)


def echo_source(messages: list[Message], prefix: str = PREFIX) -> str:
    """C: for each input line `ID HEX`, unpack, print the decoded signals, pack again (the
    generated code `prefix`.{c,h}; the plant bus's test uses it with pm3r_plant_can)."""
    cases = []
    for msg in messages:
        m = f"{prefix}_{c_message(msg.name)}"
        prints = []
        for sig in msg.signals:
            s = camel_to_snake_case(sig.name)
            prints.append(f'        printf(" {sig.name}=%.17g", {m}_{s}_decode(v.{s}));')
        body = "\n".join(prints)
        cases.append(
            f"""    case {msg.frame_id}u: {{
        struct {m}_t v;
        if ({m}_unpack(&v, in, n) != 0) return -1;
        if ({m}_pack(out, &v, sizeof(out)) != (int){msg.length}) return -1;
        print_hex(out, {msg.length}u);
{body}
        return 0;
    }}"""
        )
    return (
        f"""#include <stdint.h>
#include <stdio.h>
#include <string.h>
#include "{prefix}.h"
"""
        + """
static void print_hex(const uint8_t *b, size_t n) {
    for (size_t i = 0; i < n; ++i) printf("%02X", (unsigned)b[i]);
}

static int echo(unsigned id, const uint8_t *in, size_t n) {
    uint8_t out[64];
    memset(out, 0, sizeof(out));
    switch (id) {
"""
        + "\n".join(cases)
        + """
    default:
        return -1;
    }
}

int main(void) {
    char line[512];
    while (fgets(line, sizeof(line), stdin) != NULL) {
        unsigned id = 0;
        char hex[300];
        if (sscanf(line, "%x %299s", &id, hex) != 2) return 2;
        size_t n = strlen(hex) / 2u;
        uint8_t in[64];
        if (n > sizeof(in)) return 2;
        for (size_t i = 0; i < n; ++i) {
            unsigned byte = 0;
            if (sscanf(hex + 2u * i, "%2x", &byte) != 1) return 2;
            in[i] = (uint8_t)byte;
        }
        if (echo(id, in, n) != 0) {
            printf("ERROR");
        }
        printf("\\n");
    }
    return 0;
}
"""
    )


def _raw_range(sig: Signal) -> tuple[int, int]:
    lo = sig.minimum if sig.minimum is not None else -math_inf(sig)
    hi = sig.maximum if sig.maximum is not None else math_inf(sig)
    raw_lo = round((lo - sig.offset) / sig.scale)
    raw_hi = round((hi - sig.offset) / sig.scale)
    bits_lo = -(1 << (sig.length - 1)) if sig.is_signed else 0
    bits_hi = (1 << (sig.length - 1)) - 1 if sig.is_signed else (1 << sig.length) - 1
    return max(raw_lo, bits_lo), min(raw_hi, bits_hi)


def math_inf(sig: Signal) -> float:
    return float(1 << sig.length) * abs(sig.scale)


def value_sets(msg: Message, rng: random.Random) -> list[dict[str, float | int]]:
    def phys(sig: Signal, raw: int) -> float | int:
        value = raw * sig.scale + sig.offset
        return int(value) if sig.scale == 1 and sig.offset == 0 else value

    ranges = {s.name: _raw_range(s) for s in msg.signals}
    sets = [
        {s.name: phys(s, ranges[s.name][0]) for s in msg.signals},
        {s.name: phys(s, ranges[s.name][1]) for s in msg.signals},
        {s.name: phys(s, min(max(0, ranges[s.name][0]), ranges[s.name][1])) for s in msg.signals},
    ]
    for sig in msg.signals:
        for number in sig.choices or {}:
            base = dict(sets[2])
            base[sig.name] = int(number)
            sets.append(base)
    for _ in range(RANDOM_SETS):
        sets.append({s.name: phys(s, rng.randint(*ranges[s.name])) for s in msg.signals})
    return sets


def build_echo(messages: list[Message], work: Path, prefix: str = PREFIX) -> Path:
    """echo_source of the messages compiled with CWARN against the generated prefix.c."""
    src = work / "echo.c"
    src.write_text(echo_source(messages, prefix))
    exe = work / "echo"
    argv = ["cc", *CWARN, "-O1", f"-I{GEN}", str(src), str(GEN / f"{prefix}.c"), "-o", str(exe)]
    proc = subprocess.run([*argv, "-lm"], capture_output=True, text=True, check=False, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return exe


Case = tuple[Message, dict[str, float | int], bytes]


def echo_cases(messages: list[Message], rng: random.Random) -> list[Case]:
    """Every message with each of its value sets, and cantools' bytes of them."""
    return [
        (msg, values, bytes(msg.encode(values, strict=True)))
        for msg in messages
        for values in value_sets(msg, rng)
    ]


def check_echo(exe: Path, cases: list[Case]) -> None:
    """The echo program's answer to every case: the same bytes packed again, and each signal
    decoded by the C as cantools decodes it, within half an LSB of the value sent."""
    stdin = "".join(f"{m.frame_id:x} {data.hex()}\n" for m, _, data in cases)
    proc = subprocess.run(
        [str(exe)], input=stdin, capture_output=True, text=True, check=True, timeout=60
    )
    lines = proc.stdout.splitlines()
    assert len(lines) == len(cases)
    for (msg, values, data), line in zip(cases, lines, strict=True):
        assert not line.startswith("ERROR"), f"{msg.name}: the C refused {data.hex()}"
        hex_out, *fields = line.split(" ")
        assert bytes.fromhex(hex_out) == data, f"{msg.name}: C repacked different bytes"
        c_values = {k: float(v) for k, v in (f.split("=", 1) for f in fields)}
        py_values = msg.decode(data, decode_choices=False)
        assert isinstance(py_values, dict)
        assert set(c_values) == {s.name for s in msg.signals}
        for sig in msg.signals:
            # The C and cantools compute raw * scale + offset in double: equal exactly; and
            # the value sent comes back within half an LSB (exactly, for these raw values).
            py_value = py_values[sig.name]
            assert isinstance(py_value, int | float)
            assert c_values[sig.name] == float(py_value), (msg.name, sig.name)
            assert abs(c_values[sig.name] - float(values[sig.name])) <= 0.5 * sig.scale


@pytest.fixture(scope="module")
def echo_program(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_echo(list(Protocol().db.messages), tmp_path_factory.mktemp("can_echo"))


def test_every_frame_python_c_python(echo_program: Path) -> None:
    protocol = Protocol()
    cases = echo_cases(list(protocol.db.messages), random.Random(20240601))
    names = {m.name for m, _, _ in cases}
    # 3 x 9 per-node, Setpoint, Wrench, SetpointCompact
    assert len(names) == len(protocol.db.messages) == 30
    check_echo(echo_program, cases)
