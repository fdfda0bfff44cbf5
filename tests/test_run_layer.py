"""The run layer from Python (coupling.run): the same run as ``bfcdem run``, stops and
restarts, no side effects at import, and the clean-up of stale numba caches."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from coupling.run import prepare_run, run_case

# the built-in case runs at the paper's step, with a warning about its contact resolution
pytestmark = pytest.mark.filterwarnings("ignore:only .* steps per")

STEPS = 400          # of the built-in drum-default (1,000 particles), enough for contacts and a wall


def same_checkpoints(a, b) -> bool:
    with np.load(a) as x, np.load(b) as y:
        return sorted(x.files) == sorted(y.files) and all(np.array_equal(x[k], y[k]) for k in x.files)


def test_a_script_run_ends_bit_for_bit_where_bfcdem_run_does(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = subprocess.run([sys.executable, "-m", "coupling.cli", "run", "--steps", str(STEPS), "--out", "cli", "--quiet"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    outcome = run_case(out=tmp_path / "script", steps=STEPS, quiet=True)
    assert (outcome.status, outcome.steps, outcome.particles, outcome.remaining) == ("finished", STEPS, 1000, 1000)
    assert outcome.folder == tmp_path / "script" and outcome.case.name == "drum-default"
    assert same_checkpoints(tmp_path / "cli" / "checkpoint.npz", tmp_path / "script" / "checkpoint.npz")
    cli_files = sorted(p.name for p in (tmp_path / "cli").iterdir())
    assert sorted(p.name for p in outcome.folder.iterdir()) == cli_files
    assert {"run.json", "bed.png", "particles.pvd"} <= set(cli_files)


def test_a_signal_stops_a_script_run_with_a_checkpoint_that_continues_bitwise(tmp_path):
    from coupling import load_case
    before = signal.getsignal(signal.SIGTERM)
    run = prepare_run("drum-default", out=tmp_path / "stopped", steps=STEPS, quiet=True)
    run.sim.every(100, lambda sim: os.kill(os.getpid(), signal.SIGTERM) if sim.step_count == 100 else None)
    outcome = run.run()
    assert (outcome.status, outcome.stopped_by) == ("stopped", signal.SIGTERM)
    assert isinstance(outcome.error, RuntimeError) and "stopped at step" in str(outcome.error)
    assert signal.getsignal(signal.SIGTERM) is before           # the run's handler ended with it
    assert outcome.checkpoint == tmp_path / "stopped" / "checkpoint.npz"
    done = json.loads(bytes(np.load(outcome.checkpoint)["meta"]).decode())["step"]
    assert 100 <= done < STEPS
    rest = run_case(restart=str(outcome.checkpoint), out=tmp_path / "rest", steps=STEPS - done, quiet=True)
    assert rest.status == "finished"
    straight = run_case(load_case("drum-default"), out=tmp_path / "straight", steps=STEPS, quiet=True)
    assert straight.status == "finished"
    assert same_checkpoints(tmp_path / "rest" / "checkpoint.npz", tmp_path / "straight" / "checkpoint.npz")


def test_a_restart_beside_another_case_is_refused(tmp_path):
    from coupling import CaseError
    first = run_case(out=tmp_path / "a", steps=100, quiet=True)
    with pytest.raises(CaseError, match=r"continues case 'drum-default', and the case given, 'drum-case1', differs"):
        run_case("drum-case1", restart=str(first.checkpoint), out=tmp_path / "b")
    assert not (tmp_path / "b").exists()


def test_importing_the_command_line_changes_no_environment():
    code = ("import os; before = dict(os.environ); import coupling.cli; "
            "assert dict(os.environ) == before, set(os.environ) ^ set(before)")
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_NUM_THREADS"}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env)
    assert r.returncode == 0, r.stderr


def test_no_library_module_imports_the_command_line():
    """The command line sits on the library, never the other way round (no cycle)."""
    import ast
    from pathlib import Path
    root = Path(__file__).resolve().parents[1]
    importers = []
    for package in ("coupling", "particles", "fluid", "grids"):
        for path in sorted((root / package).rglob("*.py")):
            if path.name == "cli.py" and package == "coupling":
                continue
            for node in ast.walk(ast.parse(path.read_text())):
                names = [a.name for a in node.names] if isinstance(node, (ast.Import, ast.ImportFrom)) else []
                module = (node.module or "") if isinstance(node, ast.ImportFrom) else ""
                if module in ("cli", "coupling.cli") or "coupling.cli" in names or \
                        (module in ("", "coupling") and "cli" in names):
                    importers.append(path.relative_to(root).as_posix())
    assert importers == []


def _cache_folders(root, age_days: dict):
    for name, days in age_days.items():
        (root / name).mkdir(parents=True)
        (root / name / "kernel.nbi").write_text("x")
        stamp = time.time() - days * 86400
        os.utime(root / name, (stamp, stamp))


def test_stale_numba_caches_go_only_when_asked(tmp_path, monkeypatch):
    import particles
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    root = tmp_path / "bfcdem"
    current = particles.numba_cache_dir()
    assert current.parent == root and current.name.startswith("numba-")
    _cache_folders(root, {"numba-old": 8, "numba-recent": 2, current.name: 30, "other-old": 30})
    # importing the package keys the cache and deletes nothing
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    r = subprocess.run([sys.executable, "-c", "import particles, numba; print(numba.config.CACHE_DIR)"],
                       capture_output=True, text=True, timeout=120, env=env)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == str(current)
    assert (root / "numba-old").is_dir()
    assert particles.drop_stale_numba_caches() == [root / "numba-old"]
    assert sorted(p.name for p in root.iterdir()) == sorted(["numba-recent", current.name, "other-old"])


def test_an_edit_to_any_kernel_package_keys_a_fresh_numba_cache(tmp_path):
    """The coupling's fused update inlines grids' location and the fluid laws: an edit
    to any of those packages must compile anew, not run the cached old code."""
    import shutil

    import particles
    top = Path(particles.__file__).resolve().parent.parent
    for package in particles.KERNEL_PACKAGES:
        shutil.copytree(top / package, tmp_path / package, ignore=shutil.ignore_patterns("__pycache__"))
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["PYTHONPATH"] = str(tmp_path)

    def key():
        r = subprocess.run([sys.executable, "-c", "import particles; print(particles.numba_cache_dir().name)"],
                           capture_output=True, text=True, timeout=120, env=env, cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        return r.stdout.strip()

    keys = [key()]
    for package in particles.KERNEL_PACKAGES:
        module = sorted((tmp_path / package).glob("*.py"))[-1]
        module.write_text(module.read_text() + "\n# an edit\n")
        keys.append(key())
    assert len(set(keys)) == len(keys), keys


def test_bfcdem_run_drops_stale_caches_at_its_start(tmp_path, monkeypatch, capsys):
    from coupling.cli import main
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.chdir(tmp_path)
    _cache_folders(tmp_path / "bfcdem", {"numba-old": 8})
    assert main(["run", "missing.toml", "--quiet"]) == 2
    assert "missing.toml" in capsys.readouterr().err
    assert not (tmp_path / "bfcdem" / "numba-old").exists()
