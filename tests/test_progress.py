"""The progress line: on a terminal only, rank 0 only, not with quiet; erased at the end."""
import io
import os
import pty
import subprocess
import sys

import pytest

import mpmx
from conftest import ROOT, write_input
from mpmx.progress import Progress, _clock


class FakeTerminal(io.StringIO):
    def isatty(self):
        return True


def small_input(tmp_path):
    return write_input(tmp_path, lambda d: d["Solver"].update({"number of increments": 4}) or
                       d["Output Data"].update({"vtu data": "no", "vtk data": "no"}))


def test_text_and_clock():
    p = Progress(stream=FakeTerminal())
    p.start(20, 1.0)
    assert p.text(5, 0.25, 3.0) == \
        "increment 5/20 | time 0.250 of 1 | elapsed 3.0 s | ETA 9.0 s"
    assert p.text(0, 0.0, 0.0).endswith("ETA ?")
    assert _clock(185) == "3 min 05 s" and _clock(3720) == "1 h 02 min"


def test_enabled_only_on_a_terminal_rank_0_not_quiet():
    assert Progress(stream=FakeTerminal()).enabled
    assert not Progress(stream=io.StringIO()).enabled  # a pipe or a log file
    assert not Progress(rank=1, stream=FakeTerminal()).enabled
    assert not Progress(quiet=True, stream=FakeTerminal()).enabled


def test_run_on_a_terminal_shows_the_line(tmp_path, monkeypatch, capsys):
    term = FakeTerminal()
    monkeypatch.setattr(sys, "stderr", term)
    mpmx.run(small_input(tmp_path))
    text = term.getvalue()
    for k in range(1, 5):
        assert f"\r\033[Kincrement {k}/4 | time {k / 4:.3f} of 1 | elapsed " in text
    assert text.endswith("\r\033[K")  # erased at the end
    assert "increment 1/4" not in capsys.readouterr().out  # never in the log


def test_no_line_when_quiet_or_not_a_terminal(tmp_path, monkeypatch):
    term = FakeTerminal()
    monkeypatch.setattr(sys, "stderr", term)
    mpmx.run(small_input(tmp_path), quiet=True)
    assert term.getvalue() == ""
    pipe = io.StringIO()
    monkeypatch.setattr(sys, "stderr", pipe)
    mpmx.run(small_input(tmp_path / "b"))
    assert "increment" not in pipe.getvalue()


@pytest.mark.skipif(not hasattr(pty, "openpty"), reason="no pty")
def test_cli_on_a_pty_and_on_a_pipe(tmp_path):
    path = small_input(tmp_path)
    cmd = [sys.executable, "-m", "mpmx", "run", str(path)]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    master, slave = pty.openpty()
    proc = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=slave, env=env, timeout=600)
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 65536)
        except OSError:
            break
        if not data:
            break
        chunks.append(data)
    os.close(master)
    assert proc.returncode == 0
    assert b"increment 4/4" in b"".join(chunks)
    piped = subprocess.run(cmd, capture_output=True, env=env, timeout=600)
    assert piped.returncode == 0 and b"increment 4/4" not in piped.stderr + piped.stdout


def test_the_log_ends_with_what_newton_and_the_linear_solver_did(tmp_path, capsys):
    """Before 'Simulation complete!': the Newton iterations, the increments and the linear
    solver's solves, factorisations (numeric only ones) and times, as the result holds them."""
    import re

    res = mpmx.run(write_input(tmp_path), output_dir=tmp_path / "out")
    lines = capsys.readouterr().out.splitlines()
    end = max(i for i, line in enumerate(lines) if line.startswith("Simulation complete!"))
    summary = next(line for line in reversed(lines[:end]) if line)
    s = res.solver
    iterations = sum(h.iterations for h in res.increments)
    expected = (rf"Newton: {iterations} iterations in {len(res.increments)} increments; linear solver "
                rf"mumps: {s['solves']} solves \S+ s, {s['factorizations']} factorisations \S+ s"
                rf" \({s['numeric_only']} numeric only\)$")
    assert s["numeric_only"] > 0 and re.match(expected, summary), summary
