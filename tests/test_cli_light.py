"""Building the ``memorytalker`` parser is light: no torch (nor transformers) is imported, so
``memorytalker --help`` and a bad option answer at once (issue 20: one light command module
per subcommand, :mod:`memorytalker.commands`, its implementation imported inside ``run()``)."""

from __future__ import annotations

import subprocess
import sys

HEAVY = ("torch", "transformers", "ctranslate2", "pocketsphinx", "numba")


def _loaded_after(code: str) -> list[str]:
    probe = (f"import sys\n{code}\n"
             f"print(' '.join(m for m in {HEAVY!r} if m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return out.stdout.split()


def test_building_the_parser_imports_no_torch():
    assert _loaded_after("import memorytalker.cli\nmemorytalker.cli.build_parser()") == []


def test_the_light_command_modules_import_no_torch():
    code = ("from memorytalker.commands import eval, import_release, infer, lipsync, synth\n"
            "from memorytalker.model.decode_options import add_decode_arguments\n"
            "from memorytalker.utils.files import output_path_arg")
    assert _loaded_after(code) == []


def test_the_probe_can_fail():
    """The negative control: importing the implementation does load torch."""
    assert "torch" in _loaded_after("import memorytalker.evaluation.evaluate")


def test_every_subcommand_runs_its_command_module():
    from memorytalker import commands
    from memorytalker.cli import build_parser

    parser = build_parser()
    for argv, module in ((["infer", "a.wav", "-o", "o.npz"], "infer"), (["lipsync", "a.wav"], "lipsync"),
                         (["import-release", "r.pth", "-o", "o.safetensors", "--dataset", "vocaset",
                           "--template", "t.npy"], "import_release"),
                         (["eval", "--checkpoint", "c", "--data", "d"], "eval"),
                         (["data", "synth", "--out", "d"], "synth")):
        func = parser.parse_args(argv).func
        assert func.__module__ == f"{commands.__name__}.{module}" and func.__name__ == "run", argv
