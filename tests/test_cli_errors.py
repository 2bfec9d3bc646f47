"""Mistakes and interruptions on the command line, made as a user makes them: every one ends in
one line on stderr, no traceback, exit status 2 (130 for Ctrl-C), before any heavy work."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HELD = "HELD"  # placeholder in an invocation: a folder another process holds (see the fixture)


def talos_throw(*args: str) -> list[str]:
    return [sys.executable, "-m", "benchmarks.cli", *args]


def message_lines(stderr: bytes) -> list[str]:
    """The lines of ``stderr`` that are not progress bars (tqdm redraws a bar after a ``\\r``;
    a message printed into a bar's line would be dropped here, and the test would see it)."""
    return [line for line in stderr.decode().split("\n") if line.strip() and "\r" not in line]


def assert_one_line(proc: subprocess.CompletedProcess | subprocess.Popen, stderr: bytes, code: int) -> str:
    text = stderr.decode(errors="replace")
    assert "Traceback" not in text, text
    lines = message_lines(stderr)
    assert proc.returncode == code, text
    assert len(lines) == 1, text
    assert lines[0].startswith("talos-throw"), text
    return lines[0]


# (arguments, text the one error line must contain)
BAD_INVOCATIONS = [
    # seeds, counts and workers are checked by the parser, naming the option
    (["throw", "--target", "1.4", "0.5", "--seed", "-1"], "--seed"),
    (["learn", "--seed", "-1"], "--seed"),
    (["learn", "--budget", "0"], "--budget"),
    (["learn", "--budget", "many"], "--budget"),
    (["learn", "--n-envs", "0"], "--n-envs"),
    (["data", "build", "--workers", "0"], "--workers"),
    (["data", "build", "--n-ae", "3"], "--n-ae"),
    (["data", "report", "--targets", "0"], "--targets"),
    (["codec", "train", "--database", "D_s", "--latent", "0"], "--latent"),
    (["codec", "train", "--database", "D_s", "--latent", "76"], "--latent"),
    (["codec", "train", "--database", "D_x", "--latent", "4"], "did you mean D_s"),
    (["bench", "cdmp", "--seed", "-3"], "--seed"),
    (["bench", "gap", "--workers", "0"], "--workers"),
    (["bench", "latent-vs-cdmp", "--workers", "0"], "--workers"),
    (["bench", "reach", "--grid", "1"], "--grid"),
    (["bench", "gap", "--physics", "nope=1"], "unknown physics parameter"),
    (["bench", "gap", "--physics", "friction=abc"], "--physics friction"),
    (["bench", "latent-vs-cdmp", "--set", "n_seeds=abc"], "n_seeds"),
    (["bench", "latent-vs-cdmp", "--set", "n_seedz=2"], "did you mean n_seeds"),
    (["bench", "latent-vs-cdmp", "--set", "n_seeds"], "FIELD=VALUE"),
    (["bench", "ae-grid", "--set", "spaces=cdmp"], "--set"),
    (["bench", "ae-grid", "--set", "latents=2,three"], "--set latents: expected an integer, got 'three'"),
    (["bench", "ae-grid", "--set", "version=v9"], "unknown data version 'v9'"),
    (["bench", "agents-x-spaces", "--agents", "power,cmaez"], "did you mean cmaes"),
    # names: commands, envs, agents, spaces, databases
    (["thorw", "--target", "1", "1"], "did you mean throw"),
    (["bench", "latent-vs-cmdp"], "did you mean latent-vs-cdmp"),
    (["data", "reprot"], "did you mean report"),
    (["throw", "--target", "1.4", "0.5", "--env", "TalosThrow-v2"], "did you mean throwing/TalosThrow-v2"),
    (["throw", "--target", "1.4", "0.5", "--env", "throwing/TalosThrow-v1"], "did you mean"),
    (["throw", "--target", "1.4", "0.5", "--env", "CartPole-v1"], "not a throwing env"),
    (["throw", "--target", "1.4", "0.5", "--env", "throwing/TalosThrowJoint-v2"], "step-based"),
    (["learn", "--env", "TalosThrowRealityGap-v2"], "did you mean throwing/TalosThrowRealityGap-v2"),
    (["learn", "--agent", "powr"], "did you mean power"),
    (["learn", "--space", "latnet"], "did you mean latent"),
    (["learn", "--agent", "power", "--space", "joint"], "step-based"),
    (["learn", "--scale-data", "D_nope"], "--scale-data"),
    (["learn", "--env", "throwing/TalosThrowLatent-v2"], "base env"),
    # targets
    (["throw", "--target", "5", "0.5"], "outside the target area"),
    (["throw", "--target", "1.4"], "--target"),
    (["throw", "--target", "far", "high"], "--target"),
    (["throw"], "--target"),
    (["learn", "--target", "9", "9"], "outside the target area"),
    # input files
    (["throw", "--target", "1.4", "0.5", "--params", "/nonexistent/theta.json"], "--params"),
    (["throw", "--target", "1.4", "0.5", "--params", "BAD_JSON"], "--params"),
    (["throw", "--target", "1.4", "0.5", "--params", "SHORT_JSON"], "76"),
    (
        [
            "throw",
            "--target",
            "1.4",
            "0.5",
            "--env",
            "throwing/TalosThrowResidual-v2",
            "--params",
            "SHORT_JSON",
        ],
        "--params",
    ),  # fmt: skip
    (["codec", "eval", "/nonexistent.npz"], "/nonexistent.npz"),
    (["codec", "eval", "FILE"], "not a talos-throwing file"),
    (["bench", "sensitivity", "--data", "/nonexistent"], "/nonexistent"),
    (["learn", "--tuned", "-1"], "--tuned"),
    (["data", "report", "/nonexistent/folder"], "/nonexistent/folder"),
    # output paths, each checked before the work
    (["throw", "--target", "1.4", "0.5", "--json", "TMP"], "--json"),
    (["learn", "--json", "TMP"], "--json"),
    (["bench", "cdmp", "--json", "TMP"], "--json"),
    (["data", "report", "--json", "TMP"], "talos-throw data report: error: --json"),
    (["codec", "eval", "--json", "TMP"], "--json"),
    (["throw", "--target", "1.4", "0.5", "--json", "/proc/x.json"], "--json"),
    (["throw", "--target", "1.4", "0.5", "--video", "/proc/x.gif"], "--video"),
    (["learn", "--plot", "/proc/x.png"], "--plot"),
    (["learn", "--plot", "TMP/curve.xyz"], "--plot"),
    (["data", "report", "--figure", "/proc/x.png"], "--figure"),
    (["data", "report", "--pca-figure", "TMP/pca.doc"], "--pca-figure: cannot save a figure as 'pca.doc'"),
    (["throw", "--target", "1.4", "0.5", "--json", "/dev/null"], "not a regular file"),
    (["throw", "--target", "1.4", "0.5", "--video", "/nonexistent/dir/x.gif"], "does not exist"),
    (["throw", "--target", "1.4", "0.5", "--video", "TMP/x.avi"], ".gif or .mp4"),
    (["throw", "--target", "1.4", "0.5", "--video", "TMP"], "--video"),
    (["codec", "train", "--database", "D_s", "--latent", "4", "--out", "TMP/codec.txt"], ".npz"),
    (["bench", "latent-vs-cdmp", "--out", "/proc/results"], "--out"),
    (["bench", "latent-vs-cdmp", "--out", "FILE"], "--out"),
    (["data", "build", "--out", "/proc/data"], "--out"),
    # a folder another live run holds
    (["data", "build", "--out", HELD], "holder-of-the-folder"),
    (["bench", "latent-vs-cdmp", "--quick", "--out", HELD], "holder-of-the-folder"),
]


@pytest.fixture(scope="module")
def held_folder(tmp_path_factory):
    """A folder that another live process holds, as a running ``bench --out`` would."""
    folder = tmp_path_factory.mktemp("held")
    code = (
        "import sys, time\nfrom throwing_env.io import hold_folder\n"
        "with hold_folder(sys.argv[1], 'holder-of-the-folder'):\n    print('held', flush=True)\n"
        "    time.sleep(600)\n"
    )
    holder = subprocess.Popen([sys.executable, "-c", code, str(folder)], stdout=subprocess.PIPE, cwd=ROOT)
    assert holder.stdout.readline() == b"held\n"
    yield folder, holder.pid
    holder.kill()
    holder.wait()


def _fill(args: list[str], tmp: Path, held: Path) -> list[str]:
    (tmp / "bad.json").write_text("[1, 2")
    (tmp / "short.json").write_text("[1, 2, 3]")
    (tmp / "file").write_text("")
    names = {"TMP": str(tmp), "BAD_JSON": str(tmp / "bad.json"), "SHORT_JSON": str(tmp / "short.json")}
    names |= {"FILE": str(tmp / "file"), HELD: str(held)}
    return [a.replace("TMP", str(tmp)) if a.startswith("TMP/") else names.get(a, a) for a in args]


@pytest.mark.parametrize(("args", "expected"), BAD_INVOCATIONS, ids=[" ".join(a) for a, _ in BAD_INVOCATIONS])
def test_a_bad_invocation_is_one_line_and_exit_2(args, expected, tmp_path, held_folder):
    folder, holder_pid = held_folder
    proc = subprocess.run(
        talos_throw(*_fill(args, tmp_path, folder)), capture_output=True, cwd=tmp_path, timeout=120
    )
    line = assert_one_line(proc, proc.stderr, 2)
    assert expected in line, line
    assert proc.stdout == b"", proc.stdout  # nothing printed before the error (no table header)
    if HELD in args:
        assert f"PID {holder_pid}" in line
    assert not Path("/nonexistent").exists()  # no folder made at the root for a missing one
    assert not list(tmp_path.glob("results*"))  # refused runs leave no results folder


def test_a_training_that_diverges_is_one_line_and_exit_2(tmp_path):
    # Found during the work, not before it: SAC's networks go to NaN at this learning rate.
    args = ["learn", "--agent", "sac", "--space", "pca", "--budget", "40", "--tuned", "1000"]
    proc = subprocess.run(talos_throw(*args), capture_output=True, cwd=tmp_path, timeout=300)
    line = assert_one_line(proc, proc.stderr, 2)
    assert "sac's training diverged" in line and "non-finite" in line and "learning rate 1000" in line, line


@pytest.mark.parametrize(
    ("args", "started", "resumable"),
    [
        (["throw", "--target", "1.7", "0.5", "--video", "throw.gif"], b"landed at", False),
        (["learn", "--budget", "500"], b"throw/s", False),
        (["bench", "latent-vs-cdmp", "--quick", "--out", "results"], b"cell", True),
        (["data", "build", "--out", "data", "--n-ae", "40"], b"throw/s", True),
    ],
    ids=["throw --video", "learn", "bench latent-vs-cdmp --quick", "data build"],
)
def test_ctrl_c_is_one_line_and_exit_130(args, started, resumable, tmp_path):
    """Ctrl-C (SIGINT to the whole process group, as a terminal sends it) once the command is at
    work: its progress bar or first output is out."""
    proc, stderr = _interrupt(talos_throw(*args), started, tmp_path)
    line = assert_one_line(proc, stderr, 130)
    assert "interrupted" in line
    assert ("rerun the same command to resume" in line) == resumable
    assert not list(tmp_path.rglob("*.tmp"))  # no half-written file left behind


def _interrupt(
    command: list[str], started: bytes, cwd: Path, sig=signal.SIGINT
) -> tuple[subprocess.Popen, bytes]:
    proc = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=cwd, start_new_session=True
    )
    seen = {"out": b"", "err": b""}

    def pump(name, stream):
        for chunk in iter(lambda: stream.read1(4096), b""):
            seen[name] += chunk

    pumps = [
        threading.Thread(target=pump, args=("out", proc.stdout), daemon=True),
        threading.Thread(target=pump, args=("err", proc.stderr), daemon=True),
    ]
    for thread in pumps:
        thread.start()
    deadline = time.monotonic() + 180
    while started not in seen["out"] + seen["err"]:
        assert proc.poll() is None, seen
        assert time.monotonic() < deadline, seen
        time.sleep(0.05)
    os.killpg(proc.pid, sig)
    proc.wait(timeout=60)
    for thread in pumps:
        thread.join(timeout=10)
    return proc, seen["err"]


def test_a_lock_left_by_a_killed_run_is_taken_over_with_a_notice(tmp_path):
    """``data build`` killed with SIGKILL (no clean-up at all) leaves its note in the lock file;
    the rerun takes the folder over, says so in one line, and goes on with the build."""
    build = talos_throw("data", "build", "--out", "data", "--n-ae", "40")
    killed, _ = _interrupt(build, b"throw/s", tmp_path, sig=signal.SIGKILL)
    assert killed.returncode == -signal.SIGKILL
    note = json.loads((tmp_path / "data" / ".lock").read_text())
    assert note["pid"] == killed.pid and "data build" in note["command"]
    rerun, stderr = _interrupt(build, b"throw/s", tmp_path)  # it got past the lock: stop it
    text = stderr.decode()
    assert "Traceback" not in text and rerun.returncode == 130, text
    notice, interrupted = message_lines(stderr)
    assert f"taking over from talos-throw data build --out data --n-ae 40 (PID {killed.pid}" in notice
    assert "rerun the same command to resume" in interrupted
    assert (tmp_path / "data" / ".lock").read_text() == ""  # released by the rerun


def _hold_elsewhere(folder: Path) -> subprocess.CompletedProcess:
    """Hold ``folder`` for a moment from another process."""
    code = "import sys\nfrom throwing_env.io import hold_folder\nwith hold_folder(sys.argv[1]):\n    pass\n"
    return subprocess.run([sys.executable, "-c", code, str(folder)], capture_output=True, cwd=ROOT)


def test_hold_folder_refuses_a_second_process_and_nests_in_one(tmp_path):
    from throwing_env.io import hold_folder

    folder = tmp_path / "out" / "deep"
    with hold_folder(folder, "the test") as held:
        assert held == folder and folder.is_dir()
        with hold_folder(folder):  # nested in the same process: a no-op
            pass
        other = _hold_elsewhere(folder)  # the nested hold's end has not released the outer one
        assert other.returncode == 1
        assert f"FolderInUse: {folder} is in use by the test (PID {os.getpid()}" in other.stderr.decode()
    assert _hold_elsewhere(folder).returncode == 0
    notes = []
    with hold_folder(folder, on_takeover=notes.append):
        pass
    assert notes == []  # released properly every time: nothing to take over


@pytest.mark.slow
def test_two_benches_on_one_folder_give_one_refusal_and_one_complete_result(tmp_path):
    """Two ``bench latent-vs-cdmp --quick --out D`` at once: one is refused by name, the other
    writes the whole result, equal to the golden quick summary (nothing lost or mixed)."""
    from tests.golden import make_golden

    command = talos_throw("bench", "latent-vs-cdmp", "--quick", "--workers", "1", "--out", "D")
    procs = [
        subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=tmp_path)
        for _ in range(2)
    ]
    outputs = [proc.communicate(timeout=900) for proc in procs]
    codes = sorted(proc.returncode for proc in procs)
    assert codes == [0, 2], [err.decode()[-2000:] for _, err in outputs]
    (winner, _), (loser, (_, refusal)) = sorted(
        zip(procs, outputs, strict=True), key=lambda p: p[0].returncode
    )
    line = assert_one_line(loser, refusal, 2)
    assert (
        f"is in use by talos-throw bench latent-vs-cdmp --quick --workers 1 --out D (PID {winner.pid}" in line
    )
    summary = json.loads((tmp_path / "D" / "latent-vs-cdmp.json").read_text())
    golden = json.loads(make_golden.EXPERIMENTS_FILE.read_text())["latent-vs-cdmp"]
    assert make_golden.exact(make_golden.drop_timing(summary)) == golden
    assert (tmp_path / "D" / ".lock").read_text() == ""


def test_ctrl_c_while_the_command_line_imports_is_one_line_and_exit_130(monkeypatch, capsys):
    """The console script (``pyproject.toml``) imports the command line under the Ctrl-C rule:
    a Ctrl-C in the half second of imports gives the same one line, not a traceback."""
    import importlib.abc
    import tomllib

    from benchmarks import console

    scripts = tomllib.loads(Path("pyproject.toml").read_text())["project"]["scripts"]
    assert scripts["talos-throw"] == "benchmarks.console:main"

    class CtrlC(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name == "benchmarks.cli":
                raise KeyboardInterrupt
            return None

    monkeypatch.delitem(sys.modules, "benchmarks.cli", raising=False)
    monkeypatch.setattr(sys, "meta_path", [CtrlC(), *sys.meta_path])
    try:
        status = console.main()
    except KeyboardInterrupt:  # caught here, so a regression fails this test, not the whole session
        pytest.fail("the Ctrl-C during the import escaped the console script")
    assert status == 130
    assert capsys.readouterr().err == "talos-throw: interrupted\n"
