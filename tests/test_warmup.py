"""``python -m mpmx.warmup`` (run by ``make setup``) compiles the kernels by running the tutorial
briefly, and leaves nothing behind in the repository."""
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_warmup_runs_the_tutorial_briefly_and_writes_no_output():
    before = set((ROOT / "examples" / "contact_cube").iterdir())
    proc = subprocess.run([sys.executable, "-m", "mpmx.warmup"], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert "numba kernels compiled and cached" in proc.stdout
    assert set((ROOT / "examples" / "contact_cube").iterdir()) == before
