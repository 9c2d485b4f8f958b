"""docs/ARCHITECTURE.md copies the inference dataclasses and the Engine's API: the copies must
name exactly the fields the code has, in its order, and only methods the Engine has, so that
the contract page cannot drift from the code unnoticed."""

from __future__ import annotations

import dataclasses
import re

import pytest

from memorytalker.model import inference
from tests.helpers import ROOT

DOC = ROOT / "docs" / "ARCHITECTURE.md"


def documented_classes(text: str) -> dict[str, tuple[list[str], list[str]]]:
    """``{class name: (fields, methods)}`` of the ```python blocks: a field is an indented
    ``name: type`` line, a method an indented ``def name(``."""
    out: dict[str, tuple[list[str], list[str]]] = {}
    for block in re.findall(r"```python\n(.*?)```", text, flags=re.S):
        name = None
        for line in block.splitlines():
            m = re.match(r"class (\w+)", line)
            if m:
                name = m.group(1)
                out[name] = ([], [])
                continue
            if name is None or not line.startswith("    "):
                continue
            m = re.match(r" {4}def (\w+)\(", line)
            if m:
                out[name][1].append(m.group(1))
                continue
            out[name][0].extend(re.findall(r"(?:^ {4}|; )(\w+): ", line))
    return out


def test_the_documented_dataclasses_are_the_code():
    classes = documented_classes(DOC.read_text())
    for name in ("Overrides", "ClipFeatures", "InferenceResult"):
        fields, _ = classes[name]
        code = [f.name for f in dataclasses.fields(getattr(inference, name))]
        assert fields == code, f"docs/ARCHITECTURE.md's {name} has {fields}, the code {code}"


def test_the_documented_engine_api_exists():
    fields, methods = documented_classes(DOC.read_text())["Engine"]
    assert {"from_checkpoint", "decode", "infer", "encode"} <= set(methods)
    missing = [m for m in methods if not callable(getattr(inference.Engine, m, None))]
    assert not missing, f"docs/ARCHITECTURE.md names Engine methods the code lacks: {missing}"
    assert {"config", "template", "slot_labels"} <= set(fields)


@pytest.mark.parametrize("edit", ["drop", "rename"])
def test_a_drifted_copy_is_caught(edit):
    """Negative control: the parser sees a field dropped from, or renamed in, the copy."""
    text = DOC.read_text()
    line = "    generic: bool = False"
    assert line in text
    text = text.replace(line, "" if edit == "drop" else "    generic_memory_only: bool = False")
    fields, _ = documented_classes(text)["Overrides"]
    assert fields != [f.name for f in dataclasses.fields(inference.Overrides)]
