"""bench/inference.py removes its temporaries on every exit, a signal included."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.helpers import ROOT, child_pids


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs /proc")
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_mid_release_bench_removes_its_temporary_folder(tmp_path, sig):
    """``bench/inference.py --release`` (its first step: a child process making a full-size
    random release checkpoint in the bench's temporary folder) gets a real signal: it exits
    with 128 + the signal number, its child is gone and the temporary folder is removed."""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = {**os.environ, "TMPDIR": str(tmp), "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, str(ROOT / "bench" / "inference.py"), "--release"],
                            cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        child = []
        while time.monotonic() < deadline and proc.poll() is None:
            child = child_pids(proc.pid)
            if child and any(tmp.iterdir()):
                break
            time.sleep(0.05)
        assert proc.poll() is None and child, "the bench should be running its first child process"
        time.sleep(1.0)                              # the child is importing torch by now
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 128 + sig, err
        assert "temporary files removed" in err and "Traceback" not in err, err
        assert list(tmp.iterdir()) == []             # nothing left in the temp folder
        for pid in child:
            assert not Path(f"/proc/{pid}").exists() or \
                Path(f"/proc/{pid}/stat").read_text().split()[2] == "Z", f"child {pid} still runs"
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        try:
            os.killpg(proc.pid, signal.SIGKILL)      # nothing of the bench's group stays behind
        except ProcessLookupError:
            pass
