"""Files read once: a command's start-up reads each input file from disk one time (hgs_runtime.files)."""

from __future__ import annotations

import builtins
import io
import os
from collections import Counter
from pathlib import Path

import pytest

from hgs_runtime import cli
from hgs_runtime.files import file_bytes, file_text, read_once

REPO = Path(__file__).resolve().parent.parent


def test_within_read_once_an_unchanged_file_is_read_once_and_a_changed_one_again(tmp_path, monkeypatch):
    path = tmp_path / "a.yaml"
    path.write_bytes(b"a: 1\r\nb: 2\n")
    reads = count_reads(monkeypatch)
    with read_once():
        assert file_bytes(path) == b"a: 1\r\nb: 2\n"
        assert file_text(path) == "a: 1\nb: 2\n"  # newlines as Path.read_text gives them
        assert reads[str(path)] == 1
        path.write_bytes(b"a: 10\n")
        os.utime(path, ns=(path.stat().st_atime_ns, path.stat().st_mtime_ns + 1_000_000))
        assert file_text(path) == "a: 10\n" and reads[str(path)] == 2
    assert file_bytes(path) == b"a: 10\n" and file_bytes(path) == b"a: 10\n"
    assert reads[str(path)] == 4  # outside read_once every call reads
    with pytest.raises(FileNotFoundError):
        with read_once():
            file_bytes(tmp_path / "missing.yaml")


def count_reads(monkeypatch) -> Counter:
    """Every file opened for reading from now on, by resolved path (open and Path.open alike)."""
    reads: Counter = Counter()
    real = io.open

    def counting(file, mode="r", *args, **kwargs):
        if isinstance(file, (str, os.PathLike)) and not any(c in mode for c in "wax+"):
            reads[str(Path(file).resolve())] += 1
        return real(file, mode, *args, **kwargs)

    monkeypatch.setattr(io, "open", counting)
    monkeypatch.setattr(builtins, "open", counting)
    return reads


def inputs(reads: Counter, *folders: Path) -> dict[str, int]:
    """The counted reads of files below ``folders`` (the checkout's config/ and dbc/, a trial)."""
    roots = [str(f.resolve()) + os.sep for f in folders]
    return {p: n for p, n in reads.items() if any(p.startswith(r) for r in roots)}


SHIPPED = (REPO / "config", REPO / "dbc")


@pytest.fixture()
def trial(tmp_path):
    out = tmp_path / "trial"
    assert cli.main(["sim", "--duration", "2", "--no-progress", "--out", str(out)]) == 0
    return out


@pytest.mark.parametrize("argv", [
    ["check-config"],
    ["dbc"],
    ["check-config", "--set", "unit=toyota-lka"],
    ["sim", "--duration", "2", "--no-progress", "--no-record"],
    ["run", "--duration", "0.3", "--no-status", "--no-record"],
], ids=lambda argv: " ".join(argv))
def test_a_commands_start_up_reads_every_input_file_once(argv, monkeypatch, capsys):
    reads = count_reads(monkeypatch)
    assert cli.main(argv) == 0, capsys.readouterr().err
    read = inputs(reads, *SHIPPED)
    assert str((REPO / "config" / "default.yaml").resolve()) in read
    assert any(p.endswith(".dbc") for p in read)
    assert {p: n for p, n in read.items() if n != 1} == {}


def test_a_replays_start_up_reads_every_input_file_once(trial, monkeypatch, capsys):
    reads = count_reads(monkeypatch)
    assert cli.main(["replay", str(trial), "--no-out"]) == 0, capsys.readouterr().err
    read = inputs(reads, *SHIPPED, trial)
    assert str((trial / "config.yaml").resolve()) in read
    assert {p: n for p, n in read.items() if n != 1} == {}
