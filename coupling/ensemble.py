"""Ensembles: one case run over several fill seeds, and its numbers pooled over them.

The drum's flows are chaotic: two runs that differ by round-off part within seconds, so
one run decides nothing.  An ensemble runs the same case K times, each member with its
own fill seed (``[fill] seed`` or ``[release] seed``: s₀, s₀+1, …, s₀+K−1), and gives
every number of the analysis as the mean over the members with a 95 % interval
(Student's t over the K members' values: mean ± t₀.₉₇₅,K−1 · s/√K).

Folder of an ensemble ``OUT``:

* ``OUT/seed-<s>.toml`` — the member's case file (the base case, its seed and any
  overrides); ``OUT/seed-<s>/`` — the member's run, an ordinary run folder;
  ``OUT/seed-<s>.log`` — its output;
* ``OUT/ensemble/`` — the pooled analysis (:mod:`coupling.ensemble_report`).

Members run as separate processes, as many at once as there are free cores; a member
whose folder holds a finished run (``run.json``) is not run again, so an interrupted
ensemble continues where it stopped.  A member folder with an unfinished run is an
error (it is never overwritten).
"""
from __future__ import annotations

import copy
import json
import math
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .case import CaseError

MEMBER_PREFIX = "seed-"


def member_seeds(data: dict, count: int) -> list[int]:
    """The members' seeds: the case's own seed and the next ``count`` − 1."""
    table = data.get("fill", data.get("release"))
    if table is None:
        raise CaseError("--seeds needs a case with a [fill] or a [release] (the seed is theirs)")
    first = table.get("seed", 0)
    if isinstance(first, bool) or not isinstance(first, int):
        raise CaseError(f"fill.seed = {first!r} is invalid; allowed: an integer")
    return [first + k for k in range(count)]


def override(data: dict, changes: dict) -> dict:
    """A copy of the case data with ``changes`` applied: dotted keys (``time.duration``,
    ``species.*.wall_friction`` for every species); a value None removes the key."""
    out = copy.deepcopy(data)
    for key, value in changes.items():
        _set(out, key.split("."), value)
    return out


def _set(node, path: list[str], value):
    head, rest = path[0], path[1:]
    if head == "*":
        keys = range(len(node))
    else:
        keys = [int(head) if isinstance(node, list) else head]
    for key in keys:
        if rest:
            _set(node.setdefault(key, {}) if isinstance(node, dict) else node[key], rest, value)
        elif value is None and isinstance(node, dict):
            node.pop(key, None)
        else:
            node[key] = value


def member_case(data: dict, seed: int, changes: dict | None = None) -> dict:
    """The case data of the member with ``seed``."""
    out = override(data, changes or {})
    table = "fill" if "fill" in out else "release"
    out[table]["seed"] = seed
    out["name"] = f"{out.get('name', 'case')}-{MEMBER_PREFIX}{seed}"
    return out


def write_case(path: Path, data: dict):
    import tomli_w

    from .output import _atomic
    _atomic(path, lambda p: p.write_text(tomli_w.dumps(data)))


def finished(folder: Path) -> bool:
    return (folder / "run.json").exists()


def members(folder: Path) -> list[Path]:
    """The finished member runs of an ensemble folder, in seed order."""
    runs = [p for p in Path(folder).glob(f"{MEMBER_PREFIX}*") if p.is_dir() and finished(p)]
    return sorted(runs, key=lambda p: int(p.name[len(MEMBER_PREFIX):]))


def default_jobs(n_ranks: int) -> int:
    """Members run at once: one per free core (each takes ``n_ranks`` cores)."""
    return max(1, (os.cpu_count() or 1) // max(1, n_ranks))


def prepare(data: dict, folder, seeds: list[int], changes: dict | None = None) -> tuple[list[Path], list]:
    """Every member's run folder, and the members still to run (their case files written)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    todo, runs = [], []
    for seed in seeds:
        run = folder / f"{MEMBER_PREFIX}{seed}"
        runs.append(run)
        if finished(run):
            continue
        if run.exists() and any(run.iterdir()):
            raise CaseError(f"{run} holds an unfinished run (no run.json); remove it to run that member again")
        case_file = folder / f"{MEMBER_PREFIX}{seed}.toml"
        write_case(case_file, member_case(data, seed, changes))
        todo.append(Member(seed, case_file, run, folder / f"{MEMBER_PREFIX}{seed}.log"))
    return runs, todo


MANIFEST = "ensemble.json"


def claim(folder, data: dict, changes: dict | None, steps: int | None):
    """Write the ensemble's manifest (its base case, overrides and step count), or check
    that the folder's manifest is the same: a folder holds one ensemble, continued, never
    mixed with another case's members."""
    folder = Path(folder)
    manifest = {"case": data, "changes": changes or {}, "steps": steps}
    path = folder / MANIFEST
    if path.exists():
        try:
            held = json.loads(path.read_text())
        except ValueError:
            raise CaseError(f"{path} is not an ensemble manifest; give another --out") from None
        if held != json.loads(json.dumps(manifest)):
            raise CaseError(f"--out {folder} holds an ensemble of another case or other settings "
                            f"({held.get('case', {}).get('name', '?')!r}); give another --out")
        return
    if folder.exists() and any(folder.iterdir()):
        raise CaseError(f"--out {folder} is not empty and holds no ensemble; give a new or empty folder")
    folder.mkdir(parents=True, exist_ok=True)
    from .output import _atomic
    _atomic(path, lambda p: p.write_text(json.dumps(manifest, indent=1) + "\n"))


def is_ensemble(folder) -> bool:
    return (Path(folder) / MANIFEST).exists()


def run_ensemble(data: dict, folder, seeds: list[int], changes: dict | None = None, n_ranks: int = 1,
                 jobs: int | None = None, steps: int | None = None, log=print) -> list[Path]:
    """Run the members that are missing; returns every member's run folder, in seed order."""
    claim(folder, data, changes, steps)
    runs, todo = prepare(data, folder, seeds, changes)
    run_members(todo, n_ranks, jobs, steps, log)
    return runs


@dataclass(frozen=True)
class Member:
    """One member still to run: its seed, case file, run folder and log."""

    seed: int
    case_file: Path
    run: Path
    log: Path


def _command(member: Member, n_ranks: int, steps: int | None) -> list[str]:
    cmd = [sys.executable, "-m", "coupling.cli", "run", str(member.case_file), "--out", str(member.run), "--quiet"]
    if n_ranks > 1:
        cmd += ["--np", str(n_ranks)]
    if steps is not None:
        cmd += ["--steps", str(steps)]
    return cmd


def run_members(todo: list[Member], n_ranks: int = 1, jobs: int | None = None, steps: int | None = None,
                log=print):
    """Run the members, ``jobs`` at a time (default: one per free core); the first failure
    stops the queue (the running ones finish) and is raised with the name of its log."""
    jobs = jobs or default_jobs(n_ranks)
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    running, failed = [], None
    queue = list(todo)
    while queue or running:
        while queue and len(running) < jobs and failed is None:
            member = queue.pop(0)
            out = open(member.log, "w")
            job = subprocess.Popen(_command(member, n_ranks, steps), stdout=out, stderr=subprocess.STDOUT, env=env)
            running.append((member, job, out, time.perf_counter()))
            log(f"bfcdem: ensemble: {member.run}: running")
        for item in list(running):
            member, job, out, t0 = item
            code = job.poll()
            if code is None:
                continue
            out.close()
            running.remove(item)
            if code != 0:
                failed = failed or (member, code)
            else:
                log(f"bfcdem: ensemble: {member.run}: done in {time.perf_counter() - t0:.0f} s")
        if failed is not None:
            queue.clear()
        time.sleep(0.2)
    if failed is not None:
        member, code = failed
        raise RuntimeError(f"ensemble member {member.run} failed (exit code {code}); its output is in {member.log}")


# ---------------------------------------------------------------- pooling over the members

def interval(values) -> dict:
    """Mean and 95 % interval of the members' values (Student's t, K − 1 degrees of
    freedom); None entries (a member without that number) are left out."""
    xs = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    out = {"mean": None, "low": None, "high": None, "members": len(xs), "values": [
        None if v is None else float(v) for v in values]}
    if not xs:
        return out
    mean = sum(xs) / len(xs)
    out["mean"] = mean
    if len(xs) < 2:
        return out
    from scipy.stats import t
    sd = math.sqrt(sum((x - mean) ** 2 for x in xs) / (len(xs) - 1))
    half = float(t.ppf(0.975, len(xs) - 1)) * sd / math.sqrt(len(xs))
    out["low"], out["high"] = mean - half, mean + half
    return out


def pool(summaries: list[dict]) -> dict:
    """The members' summaries pooled leaf by leaf: every number becomes its
    :func:`interval`; texts and lists are kept from the first member."""
    first = summaries[0]
    if isinstance(first, dict):
        keys = [k for k in first if all(isinstance(s, dict) and k in s for s in summaries)]
        return {k: pool([s[k] for s in summaries]) for k in keys}
    if all(v is None or (isinstance(v, (int, float)) and not isinstance(v, bool)) for v in summaries):
        if all(v is None for v in summaries):
            return None
        return interval(summaries)
    if all(isinstance(v, list) and len(v) == len(first) and all(isinstance(x, (int, float)) for x in v)
           for v in summaries) and first:
        return [float(np.mean([v[k] for v in summaries])) for k in range(len(first))]     # a histogram: the mean
    return first


def read_summary(run: Path) -> dict:
    return json.loads((Path(run) / "analysis" / "summary.json").read_text())
