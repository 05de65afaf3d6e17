"""The CLI's front door: --version, and a reader that goes away early (`| head`) is not a traceback."""

from __future__ import annotations

import subprocess
import sys

import robust_rl
from robust_rl.cli import main


def test_version(capsys):
    try:
        main(["--version"])
    except SystemExit as exc:  # argparse's version action exits 0
        assert exc.code == 0
    assert capsys.readouterr().out.strip() == f"robust-rl {robust_rl.__version__}"


def test_broken_pipe_exits_quietly():
    """`robust-rl zoo list --markdown | head -0`: the reader has gone before the first line is written."""
    import os

    read_end, write_end = os.pipe()
    os.close(read_end)  # nobody will read: every write gets EPIPE
    proc = subprocess.run([sys.executable, "-m", "robust_rl.cli", "zoo", "list", "--markdown"], stdout=write_end,
                          stderr=subprocess.PIPE, timeout=120)
    os.close(write_end)
    err = proc.stderr.decode()
    assert proc.returncode == 0, err
    assert "Traceback" not in err and "BrokenPipe" not in err and "Exception ignored" not in err
