"""`scripts/octo_selfcheck.py`: the adapter against the REAL Octo code, where Octo is installed (docs/octo.md).

CI has no Octo (it is not on PyPI), so there the full self-check skips with its reason and only the script's
answer without Octo is checked. In a venv with Octo, ``OCTO_SELFCHECK_ARGS`` passes options through (offline:
``--t5 DIR --tokenizer DIR``), as ``make octo-selfcheck`` does.
"""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "octo_selfcheck.py"


def real_octo_installed() -> bool:
    # The fake in tests/fake_octo has no vision encoders; a fresh interpreter does not see it.
    probe = [sys.executable, "-c", "import octo.model.components.vit_encoders"]
    return subprocess.run(probe, capture_output=True, timeout=120).returncode == 0


def test_selfcheck_without_octo_says_so_in_one_line():
    if real_octo_installed():
        pytest.skip("real Octo is installed here: the full self-check below runs instead")
    proc = subprocess.run([sys.executable, str(SCRIPT)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Octo is not installed here" in lines[0] and "docs/octo.md" in lines[0]


@pytest.mark.slow
def test_selfcheck_passes_against_real_octo(tmp_path):
    if not real_octo_installed():
        pytest.skip("real Octo is not installed (not on PyPI; docs/octo.md installs it): no self-check")
    extra = shlex.split(os.environ.get("OCTO_SELFCHECK_ARGS", ""))
    cmd = [sys.executable, str(SCRIPT), "--out", str(tmp_path / "octo_small"), "--steps", "8", *extra]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=3600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    table = proc.stdout.split("\ncheck")[1]
    assert "FAIL" not in table and table.count(" pass ") >= 8
