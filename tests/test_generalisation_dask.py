"""``cenav generalise --executor dask://HOST:PORT`` with a real ``dask scheduler`` and ``dask worker`` on loopback.

The same benchmark on this machine's cores and on the cluster writes the same files, byte for byte (every
noise draw is keyed by its seed); with ``ce``, trained on this machine, only the training's wall time differs.  A cluster that loses its last worker ends the run with exit 1 and one
line; the fleets measured before stay in the output directory, and a rerun reads them back without
opening any pool (here: with the scheduler gone too).  Each test acts on a signal (the progress bar showing
a finished fleet), not after a sleep.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.conftest import REPO, run_cli
from tests.dask_cluster import HANG_S, kill, local_cluster

pytest.importorskip("distributed")
_FLEET_DONE = re.compile(rb"\b[1-9][0-9]*/[0-9]+ \[")  # the bar with at least one fleet finished
FLEETS = ["--generator-seed", "1", "--seeds", "2", "--set", "mission.steps=10"]  # 100 s missions
TINY = [*FLEETS, "--methods", "dr,straight"]


@pytest.fixture
def cluster(tmp_path: Path) -> Iterator[tuple[str, subprocess.Popen[bytes], subprocess.Popen[bytes]]]:
    """A ``dask scheduler`` and one single-thread ``dask worker`` (no nanny); yields the ``dask://``
    address, the worker and the scheduler."""
    with local_cluster(tmp_path, 1) as (address, (worker,), scheduler):
        yield address, worker, scheduler


def _files(out: Path) -> dict[str, bytes]:
    """Every file a run wrote but the figure (its PNG metadata is matplotlib's), by relative path."""
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file() and p.suffix != ".png"}


@pytest.mark.slow
def test_generalise_on_dask_writes_the_same_bytes_as_local(
    cluster: tuple[str, subprocess.Popen[bytes], subprocess.Popen[bytes]], tmp_path: Path
) -> None:
    address = cluster[0]
    for name, flags in (("local", ["--jobs", "2"]), ("dask", ["--executor", address])):
        done = run_cli("generalise", *TINY, "--count", "2", "--no-progress", *flags, "--out", str(tmp_path / name))
        assert done.returncode == 0 and "Traceback" not in done.stderr, done.stderr
    local, dask = _files(tmp_path / "local"), _files(tmp_path / "dask")
    cells = [k for k in local if k.startswith("fleets/")]
    assert len(cells) == 2 * 2 and {Path(k).parent.name for k in cells} == {"fleet-1-000", "fleet-1-001"}
    assert "generalisation.json" in local and "generalisation.md" in local
    assert local == dask


@pytest.mark.slow
def test_ce_trained_here_is_evaluated_on_the_cluster_as_locally(
    cluster: tuple[str, subprocess.Popen[bytes], subprocess.Popen[bytes]], tmp_path: Path
) -> None:
    """The policy trained on this machine travels with the seeds; only the training's wall time differs."""
    address = cluster[0]
    short = ["--set", "training.max_iterations=2", "--set", "training.samples=20", "--set", "training.elite=4"]
    argv = [*FLEETS, "--methods", "ce,straight", *short, "--count", "1", "--no-progress"]
    cells = {}
    for name, flags in (("local", ["--jobs", "1"]), ("dask", ["--executor", address])):
        out = tmp_path / name
        done = run_cli("generalise", *argv, *flags, "--out", str(out))
        assert done.returncode == 0 and "Traceback" not in done.stderr, done.stderr
        assert (out / "training" / "fleet-1-000").is_dir()  # trained here, whatever the executor
        cells[name] = {k: json.loads(v) for k, v in _files(out).items() if k.startswith("fleets/")}
    for entry in [e for c in cells.values() for e in c.values() if e["training"] is not None]:
        assert entry["training"].pop("seconds") > 0.0
    assert len(cells["local"]) == 2 and cells["local"] == cells["dask"]


@pytest.mark.slow
def test_a_cluster_that_loses_its_worker_keeps_the_measured_fleets(
    cluster: tuple[str, subprocess.Popen[bytes], subprocess.Popen[bytes]], tmp_path: Path
) -> None:
    address, worker, scheduler = cluster
    out = tmp_path / "o"
    argv = ["generalise", *TINY, "--count", "40", "--executor", address, "--out", str(out)]
    proc = subprocess.Popen([sys.executable, "-m", "eval.cli", *argv], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, cwd=REPO, env=dict(os.environ, PYTHONUNBUFFERED="1"))  # fmt: skip
    assert proc.stderr is not None
    seen = b""
    while not _FLEET_DONE.search(seen):
        chunk = os.read(proc.stderr.fileno(), 4096)
        assert chunk, seen.decode(errors="replace")
        seen += chunk
    kill(worker)
    rest = proc.communicate(timeout=HANG_S)[1].decode(errors="replace")
    lines = [ln for ln in rest.splitlines() if ln.startswith("cenav")]
    assert proc.returncode == 1 and "Traceback" not in rest, rest
    assert len(lines) == 1 and "every Dask worker is gone" in lines[0], lines
    found = re.search(r"run failed: fleet-1-(\d{3}): .*; (\d+) fleets? measured, kept in (\S+) ", lines[0])
    assert found is not None, lines[0]
    failed, kept = int(found.group(1)), int(found.group(2))
    assert 1 <= kept == failed < 40 and found.group(3) == str(out)
    for index in range(kept):
        assert len(list((out / "fleets" / f"fleet-1-{index:03d}").glob("*.json"))) == 2
    before = {k: v for k, v in _files(out).items() if k.startswith("fleets/")}
    kill(scheduler)
    again = run_cli("generalise", *TINY, "--count", str(kept), "--no-progress", "--executor", address, "--out", str(out))
    assert again.returncode == 0, again.stderr  # every fleet read back: no pool opened, no scheduler asked
    assert f"/{kept} fleets" in again.stdout
    assert {k: v for k, v in _files(out).items() if k.startswith("fleets/")} == before
