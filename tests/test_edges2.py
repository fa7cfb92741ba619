"""What a user meets at the edges: a policy of another geometry refused unless ``--force``, the progress of
``cenav run`` on long missions, policies and checkpoints stored deflated (and no larger inside than cenav
writes)."""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

from agents.planning.policy import load_policy
from common.atomic import MAX_SEALED_BYTES, open_sealed_zip, seal_zip
from common.errors import BadInput
from eval.scenario import load_scenario, to_toml, with_override
from tests.conftest import SMALL_SCENARIO, run_cli
from training.checkpoint import load_checkpoint, save_checkpoint


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    """A policy trained on the small scenario, that scenario's file and one with slave s1 started elsewhere."""
    root = tmp_path_factory.mktemp("edges2")
    small = root / "small.toml"
    small.write_text(SMALL_SCENARIO, encoding="utf-8")
    out = root / "trained"
    result = run_cli("train", str(small), "--out", str(out), "--max-iterations", "2", "--no-progress")
    assert result.returncode == 0, result.stderr
    moved = root / "moved.toml"  # the same fleet and actions, another start: the policy still loads
    moved.write_text(to_toml(with_override(load_scenario(small), "slaves.0.start", [400.0, -300.0])), encoding="utf-8")
    return out / "policy.pt", small, moved


COMMANDS = {
    "eval": ["eval", "{scenario}", "--methods", "ce", "--seeds", "1", "--jobs", "1", "--no-progress"],
    "sweep": ["sweep", "{scenario}", "--methods", "ce", "--set", "channel.kind=acoustic", "--set",
              "channel.processing_delay_s=0,5", "--seeds", "1", "--jobs", "1", "--no-progress"],
    "run": ["run", "{scenario}", "--no-progress"],
}  # fmt: skip


def _argv(command: str, scenario: Path, policy: Path, out: Path, *extra: str) -> list[str]:
    return [a.format(scenario=scenario) for a in COMMANDS[command]] + ["--policy", str(policy), "--out", str(out), *extra]


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_a_policy_of_another_geometry_is_refused_in_one_line(
    command: str, trained: tuple[Path, Path, Path], tmp_path: Path
) -> None:
    policy, _, moved = trained
    refused = run_cli(*_argv(command, moved, policy, tmp_path / "refused"))
    assert refused.returncode == 2, refused.stderr
    lines = refused.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in refused.stderr, refused.stderr
    assert f"--policy {policy.with_suffix('.npz')}: trained on another geometry (scenario 'small'" in lines[0]
    assert "--force" in lines[0]
    assert not (tmp_path / "refused" / "metrics.json").exists() and not (tmp_path / "refused" / "sweep.csv").exists()


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_force_takes_a_policy_of_another_geometry_with_a_warning(
    command: str, trained: tuple[Path, Path, Path], tmp_path: Path
) -> None:
    policy, _, moved = trained
    forced = run_cli(*_argv(command, moved, policy, tmp_path / "forced", "--force"))
    assert forced.returncode == 0, forced.stderr
    warnings = [line for line in forced.stderr.splitlines() if "trained on another geometry" in line]
    assert len(warnings) == 1 and warnings[0].startswith("cenav: warning: --policy"), forced.stderr


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_a_policy_of_the_same_geometry_needs_no_force(command: str, trained: tuple[Path, Path, Path], tmp_path: Path) -> None:
    policy, small, _ = trained
    same = run_cli(*_argv(command, small, policy, tmp_path / "same"))
    assert same.returncode == 0, same.stderr
    assert "geometry" not in same.stderr, same.stderr


# ---- cenav run: progress in simulated time, on stderr ------------------------------------------------------


def _run_in_process(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[str, str]:
    from eval.cli import main

    assert main(argv) == 0
    captured = capsys.readouterr()
    return captured.out, captured.err


def test_cenav_run_shows_simulated_time_on_stderr_and_leaves_stdout_alone(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import eval.commands.run as run_command

    scenario = tmp_path / "small.toml"
    scenario.write_text(SMALL_SCENARIO, encoding="utf-8")
    monkeypatch.setattr(run_command, "PROGRESS_DELAY_S", 0.0)  # as a mission that has run long enough
    shown_out, shown_err = _run_in_process(["run", str(scenario), "--out", str(tmp_path / "a")], capsys)
    quiet_out, quiet_err = _run_in_process(["run", str(scenario), "--out", str(tmp_path / "b"), "--no-progress"], capsys)
    steps, dt_s = 12, 10.0  # SMALL_SCENARIO's mission
    assert f"{steps * dt_s:.0f}/{steps * dt_s:.0f} simulated s" in shown_err, shown_err
    assert "simulated s" not in quiet_err
    assert shown_out.replace(str(tmp_path / "a"), "X") == quiet_out.replace(str(tmp_path / "b"), "X")
    trace_a, trace_b = (tmp_path / d / "trace.csv" for d in ("a", "b"))
    assert trace_a.read_bytes() == trace_b.read_bytes()


def test_the_bar_follows_the_node_ticks(tmp_path: Path) -> None:
    from eval.methods import make_method
    from eval.mission import run_inproc

    scenario = load_scenario("paper")
    seen: list[float] = []
    watched = run_inproc(scenario, make_method("straight", scenario), 4, seen.append)
    plain = run_inproc(scenario, make_method("straight", scenario), 4)
    steps, dt_s = scenario.mission.steps, scenario.mission.dt
    assert seen == [k * dt_s for k in range(steps + 1)]
    assert watched.records == plain.records and watched.deliveries == plain.deliveries


# ---- files stored deflated -----------------------------------------------------------------------------------


def test_checkpoints_are_deflated_and_read_back_bit_for_bit(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    table = torch.full((2, 4096, 2, 7), 1.0 / 7.0, dtype=torch.float64)
    table[:, :500] = torch.from_numpy(rng.dirichlet(np.ones(7), size=(2, 500, 2)))
    state = {"policy": {"table": table}, "history": [[{"eta": 0.5}], [{"eta": 0.25}]]}
    path = tmp_path / "policy.pt"
    save_checkpoint(path, state, {"seeds": [1, 2]})
    plain = io.BytesIO()
    torch.save({"trainer": state}, plain)
    assert path.stat().st_size < len(plain.getvalue()) / 3  # the repeated start rows cost next to nothing
    with zipfile.ZipFile(path) as archive:
        assert {i.compress_type for i in archive.infolist()} == {zipfile.ZIP_DEFLATED}
    back = load_checkpoint(path)
    assert torch.equal(back["trainer"]["policy"]["table"], table) and back["trainer"]["history"] == state["history"]
    assert torch.equal(torch.load(path, weights_only=True)["trainer"]["policy"]["table"], table)  # a plain reader too


def test_a_sealed_archive_that_would_unpack_past_the_limit_is_refused(tmp_path: Path) -> None:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("probs.npy", bytes(1 << 16))
        archive.filelist[0].file_size = 2 * MAX_SEALED_BYTES  # what the central directory declares, and readers allocate
    path = tmp_path / "policy.npz"
    path.write_bytes(seal_zip(buffer.getvalue()))
    with zipfile.ZipFile(path) as archive:
        assert archive.infolist()[0].file_size == 2 * MAX_SEALED_BYTES
    with pytest.raises(BadInput, match=r"would unpack to \d+ bytes, more than any cenav policy"):
        open_sealed_zip(path, "policy")
    with pytest.raises(BadInput, match="would unpack to"):
        load_policy(path)


def test_a_trained_policy_export_is_deflated_and_loads(trained: tuple[Path, Path, Path]) -> None:
    npz = trained[0].with_suffix(".npz")
    with zipfile.ZipFile(npz) as archive:
        assert {i.compress_type for i in archive.infolist()} == {zipfile.ZIP_DEFLATED}
        header = json.loads(np.load(io.BytesIO(npz.read_bytes()))["header"].tobytes())
    policy = load_policy(npz)
    assert policy.kind == header["kind"]


# ---- the training kernels compiled ahead, in processes without torch ----------------------------------------


def test_the_warmup_signatures_are_the_types_a_training_passes(tmp_path: Path) -> None:
    import training.kernel as kernel
    from eval.training_runs import train_variant
    from training.warmup import GROUPS, SIGNATURES, signature_code

    scenario = with_override(load_scenario(_small(tmp_path)), "training.max_iterations", 1)
    for window in ("soft", "hard"):  # each window ranks the elite with its own kernel
        windowed = with_override(with_override(scenario, "training.elite_window", 3), "cost.window", window)
        train_variant(windowed, [0, 1], tmp_path / window, "cpu", False, "t")
    seen = {name: [", ".join(signature_code(t) for t in sig) for sig in getattr(kernel, name).signatures] for name in SIGNATURES}
    assert seen == {name: [codes] for name, codes in SIGNATURES.items()}
    assert sorted(n for group in GROUPS for n in group) == sorted(SIGNATURES)


def test_a_kernel_compiled_ahead_is_loaded_from_the_cache_by_the_next_process(tmp_path: Path) -> None:
    import os
    import subprocess
    import sys

    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    warm = "from training.warmup import compile_kernels; print(sorted(compile_kernels(['window_elite'])))"
    call = (
        "import numpy as np; from training import kernel as k; "
        "k.window_elite(np.ones((2, 5, 3)), 2, np.zeros((2, 5, 3), dtype=np.int64)); "
        "s = k.window_elite.stats; print(sum(s.cache_hits.values()), sum(s.cache_misses.values()))"
    )
    first = subprocess.run([sys.executable, "-c", warm], env=env, capture_output=True, text=True, check=False, timeout=600)
    assert first.returncode == 0 and first.stdout.strip() == "['window_elite']", first.stderr
    second = subprocess.run([sys.executable, "-c", call], env=env, capture_output=True, text=True, check=False, timeout=600)
    assert second.returncode == 0, second.stderr
    assert second.stdout.split() == ["1", "0"]  # one cache hit, nothing compiled


def test_a_stale_signature_is_skipped(monkeypatch: pytest.MonkeyPatch) -> None:
    from training import warmup

    monkeypatch.setitem(warmup.SIGNATURES, "window_elite", "float64[3]")  # a kernel of three arguments
    assert warmup.compile_kernels(["window_elite"]) == {}


def _small(tmp_path: Path) -> Path:
    path = tmp_path / "small.toml"
    path.write_text(SMALL_SCENARIO, encoding="utf-8")
    return path


def test_ctrl_c_during_the_reproduction_ends_every_process_quietly(tmp_path: Path) -> None:
    import os
    import re
    import signal
    import subprocess
    import sys

    from tests.conftest import REPO

    args = ["reproduce", "--out", str(tmp_path / "r"), "--seeds", "2", "--train-seeds", "2", "--max-iterations", "500",
            "--jobs", "2", "--scenario", str(_small(tmp_path))]  # fmt: skip
    proc = subprocess.Popen(
        [sys.executable, "-m", "eval.cli", *args], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=REPO,
        env=dict(os.environ, PYTHONUNBUFFERED="1"), start_new_session=True,
    )  # fmt: skip
    assert proc.stderr is not None
    seen = b""
    try:
        while not re.search(rb"train phase-window: .*\b[1-9][0-9]*/500 \[", seen):  # training, in its own process
            chunk = proc.stderr.read1(4096)
            assert chunk, seen.decode(errors="replace")[-2000:]
            seen += chunk
        os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C reaches the whole job, as from a terminal
        err = (seen + proc.communicate(timeout=120)[1]).decode(errors="replace")
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert err.rstrip().endswith("cenav: interrupted"), err
    assert _group_ends(proc.pid), "a process of the interrupted reproduction is still running"


def _group_ends(pgid: int, bound_s: float = 30.0) -> bool:
    """Whether every process of the group ``pgid`` ends (the trainer, the workers, multiprocessing's resource
    tracker, which sees its parent's exit a moment later); ``bound_s`` bounds a hang only."""
    import os
    import time

    deadline = time.monotonic() + bound_s
    while time.monotonic() < deadline:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.05)
    return False
