"""Progress bars (tqdm): on stderr when it is a terminal, never off one or with --json.

A pseudo-terminal stands in for the user's terminal, so the library's own terminal
test is what decides.
"""

from __future__ import annotations

import fcntl
import io
import os
import pty
import select
import struct
import termios
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TextIO

from robocrane.apps.bench import run_benchmarks
from robocrane.progress import progress_bar


@contextmanager
def _terminal() -> Iterator[tuple[TextIO, list[str]]]:
    """A text stream on a pty's slave end and, after the block, what reached the master."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))  # 100 columns
    seen: list[str] = []
    stream = os.fdopen(slave, "w", encoding="utf-8", buffering=1)
    try:
        yield stream, seen
        stream.flush()
        chunks = []
        while select.select([master], [], [], 0.2)[0]:
            data = os.read(master, 65536)
            if not data:
                break
            chunks.append(data)
        seen.append(b"".join(chunks).decode("utf-8", "replace"))
    finally:
        stream.close()
        os.close(master)


def test_a_bar_draws_on_a_terminal_only() -> None:
    with _terminal() as (tty, seen):
        assert tty.isatty()
        bar = progress_bar(200, unit="poses", desc="study", stream=tty)
        bar.update(100)
        bar.update(100)
        bar.close()
    assert "study" in seen[0] and "100%" in seen[0] and "200/200" in seen[0]
    quiet = io.StringIO()  # not a terminal
    bar = progress_bar(200, unit="poses", stream=quiet)
    bar.update(200)
    bar.close()
    assert quiet.getvalue() == ""
    with _terminal() as (tty, seen):
        bar = progress_bar(200, unit="poses", stream=tty, enabled=False)  # --json
        bar.update(200)
        bar.close()
    assert seen[0] == ""


def test_the_benchmark_suite_shows_a_bar_unless_json(capsys) -> None:
    with _terminal() as (tty, seen):
        assert run_benchmarks(["kinematics"], quick=True, progress_stream=tty) == 0
    out = capsys.readouterr().out
    assert "== kinematics ==" in out and "suite" not in out  # the bar is not on stdout
    assert "bench" in seen[0] and "1/1" in seen[0] and "kinematics" in seen[0]
    with _terminal() as (tty, seen):
        assert run_benchmarks(["kinematics"], quick=True, json_output=True,
                              progress_stream=tty) == 0
    assert seen[0] == "" and capsys.readouterr().out.startswith("{")
