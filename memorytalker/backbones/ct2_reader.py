"""Reader for CTranslate2's ``model.bin`` (binary format version 6), no ctranslate2 needed.

Layout (little endian), as seen in the file and in ctranslate2's public format description:

```
uint32  binary_version                     (>= 2 carries the spec name and revision)
string  spec_name                          (e.g. "WhisperSpec")
uint32  spec_revision
uint32  num_variables
num_variables x {
    string  name                           ("encoder/layer_0/ffn/linear_0/weight")
    uint8   rank
    uint32  dims[rank]
    uint8   dtype id                       (0 f32, 1 i8, 2 i16, 3 i32, 4 f16, 5 bf16)
    uint32  num_bytes
    bytes   data[num_bytes]                (C order)
}
uint32  num_aliases
num_aliases x { string alias; string variable_name }
```

where ``string`` = ``uint16 length`` (including the terminating NUL) + bytes + NUL.
Binary versions below 4 store ``uint8 item_size`` + ``uint32 num_elements`` instead of the
dtype id and byte count; those old files are read by item size (float types only).
"""

from __future__ import annotations

import logging
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from memorytalker.errors import BackboneError

log = logging.getLogger(__name__)

#: CTranslate2 dtype ids -> numpy dtypes (bfloat16 is returned as raw uint16 words).
DTYPES: dict[int, np.dtype] = {
    0: np.dtype("<f4"),
    1: np.dtype("i1"),
    2: np.dtype("<i2"),
    3: np.dtype("<i4"),
    4: np.dtype("<f2"),
    5: np.dtype("<u2"),
}
DTYPE_NAMES = {0: "float32", 1: "int8", 2: "int16", 3: "int32", 4: "float16", 5: "bfloat16"}
MAX_BINARY_VERSION = 6


@dataclass
class CT2Model:
    """The parsed content of one ``model.bin``.

    ``variables`` maps names to read-only numpy arrays (views on the file bytes);
    ``dtypes`` holds the CTranslate2 dtype name of each; ``aliases`` maps alias -> target.
    """

    path: Path
    binary_version: int
    spec_name: str
    spec_revision: int
    variables: dict[str, np.ndarray] = field(default_factory=dict)
    dtypes: dict[str, str] = field(default_factory=dict)
    aliases: dict[str, str] = field(default_factory=dict)

    def get(self, name: str) -> np.ndarray:
        """The array called ``name`` (following aliases); BackboneError if absent."""
        name = self.aliases.get(name, name)
        try:
            return self.variables[name]
        except KeyError:
            raise BackboneError(
                f"{self.path}: the CTranslate2 model has no variable {name!r} "
                f"(is this a {self.spec_name} of the expected kind?)"
            ) from None

    def scalar(self, name: str) -> int | float:
        """A rank-0 variable as a Python number (e.g. ``encoder/num_heads``)."""
        return self.get(name).reshape(()).item()

    def num_params(self, prefix: str = "") -> int:
        """Number of float parameters (float dtypes, rank >= 1) whose name starts with prefix."""
        return int(
            sum(
                v.size
                for k, v in self.variables.items()
                if k.startswith(prefix) and v.ndim >= 1 and self.dtypes[k] in ("float32", "float16", "bfloat16")
            )
        )


class _Cursor:
    def __init__(self, buf: memoryview, path: Path) -> None:
        self.buf = buf
        self.pos = 0
        self.path = path

    def take(self, n: int) -> memoryview:
        if self.pos + n > len(self.buf):
            raise BackboneError(
                f"{self.path}: truncated CTranslate2 model (wanted {n} bytes at offset {self.pos}, "
                f"file has {len(self.buf)})"
            )
        out = self.buf[self.pos : self.pos + n]
        self.pos += n
        return out

    def unpack(self, fmt: str) -> tuple:
        return struct.unpack("<" + fmt, self.take(struct.calcsize("<" + fmt)))

    def string(self) -> str:
        (n,) = self.unpack("H")
        raw = bytes(self.take(n))
        if n == 0 or raw[-1] != 0:
            raise BackboneError(f"{self.path}: malformed string at offset {self.pos - n} (not NUL-terminated)")
        return raw[:-1].decode("utf-8")


def read_ct2_model(path: str | Path) -> CT2Model:
    """Parse a CTranslate2 ``model.bin`` (or a model directory containing one).

    Returns a :class:`CT2Model` whose arrays are zero-copy, read-only views on the file bytes.
    Raises BackboneError for a missing, truncated or unsupported file.
    """
    path = Path(path)
    if path.is_dir():
        path = path / "model.bin"
    if not path.is_file():
        raise BackboneError(f"CTranslate2 model file not found: {path}")
    data = path.read_bytes()
    cur = _Cursor(memoryview(data), path)
    (version,) = cur.unpack("I")
    if not 1 <= version <= MAX_BINARY_VERSION:
        raise BackboneError(
            f"{path}: unsupported CTranslate2 binary version {version} (this reader knows 1..{MAX_BINARY_VERSION})"
        )
    spec_name, revision = "", 1
    if version >= 2:
        spec_name = cur.string()
        (revision,) = cur.unpack("I")
    model = CT2Model(path=path, binary_version=version, spec_name=spec_name, spec_revision=revision)
    (n_vars,) = cur.unpack("I")
    for _ in range(n_vars):
        name = cur.string()
        (rank,) = cur.unpack("B")
        shape = cur.unpack(f"{rank}I") if rank else ()
        if version >= 4:
            type_id, num_bytes = cur.unpack("BI")
            if type_id not in DTYPES:
                raise BackboneError(f"{path}: variable {name!r} has unknown dtype id {type_id}")
            dtype = DTYPES[type_id]
            dname = DTYPE_NAMES[type_id]
        else:
            item_size, num_el = cur.unpack("BI")
            by_size = {4: 0, 2: 4, 1: 1}
            if item_size not in by_size:
                raise BackboneError(f"{path}: variable {name!r} has unsupported item size {item_size}")
            dtype = DTYPES[by_size[item_size]]
            dname = DTYPE_NAMES[by_size[item_size]]
            num_bytes = item_size * num_el
        n_el = int(np.prod(shape)) if shape else 1
        if n_el * dtype.itemsize != num_bytes:
            raise BackboneError(
                f"{path}: variable {name!r} declares {num_bytes} bytes but shape {shape} x {dname} "
                f"needs {n_el * dtype.itemsize}"
            )
        raw = cur.take(num_bytes)
        arr = np.frombuffer(raw, dtype=dtype).reshape(shape)
        model.variables[name] = arr
        model.dtypes[name] = dname
    if version >= 3 and cur.pos < len(data):
        (n_alias,) = cur.unpack("I")
        for _ in range(n_alias):
            alias = cur.string()
            target = cur.string()
            model.aliases[alias] = target
    if cur.pos != len(data):
        log.warning("%s: %d trailing bytes after the CTranslate2 model", path, len(data) - cur.pos)
    log.debug("read %s: %s rev %d, %d variables", path, spec_name, revision, len(model.variables))
    return model
