"""The executor (local pool, Ray), the output lock, and kill-and-resume identity of every job.

A *kill* is an exception raised in the driver after k records were persisted (for the JSONL logs
it first writes half a line, as a process killed mid-write leaves): the tasks in flight are
abandoned, and the rerun must produce exactly what an uninterrupted run produces. The Ray tests
share one local Ray instance (module fixture, ~5 s to start).
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import executor_jobs as jobs
import numpy as np
import pytest
from test_table1 import problem_dir  # noqa: F401  (the module fixture: 3 Magician problems)

from cbfinc import cli, files
from cbfinc.cbf import collect
from cbfinc.cbf.collect import CollectSettings, collect_dataset
from cbfinc.errors import CbfincError, FileFormatError, InvalidInputError
from cbfinc.experiments.grading import GenerationSettings
from cbfinc.experiments.problem_candidates import Thresholds, read_checkpoint
from cbfinc.experiments.problem_sets import generate_problem_sets
from cbfinc.experiments.table1 import TIMING_FIELDS, Table1Settings, read_rows, run_table1
from cbfinc.infra.executor import ExecutorSettings, Job, run_job
from cbfinc.infra.output_lock import OutputLock, OutputLockedError, folder_lock
from cbfinc.planning.bitstar import BitStarSettings

SERIAL = ExecutorSettings(workers=1)
POOL = ExecutorSettings(workers=2)


@pytest.fixture(scope="module")
def ray_instance():
    """One local Ray instance (2 CPUs) for every Ray test of this module."""
    ray = pytest.importorskip("ray")
    from ray import cloudpickle

    # Ray workers cannot import the test folder's modules: send the helper jobs by value
    cloudpickle.register_pickle_by_value(jobs)
    # log_to_driver=False: Ray's own processes (gcs_server, workers) must not print into the
    # captured stderr of the CLI tests that run while this module-scoped instance lives
    ray.init(num_cpus=2, include_dashboard=False, logging_level="WARNING", log_to_driver=False)
    yield ExecutorSettings(backend="ray", workers=2)
    ray.shutdown()
    cloudpickle.unregister_pickle_by_value(jobs)


# in-process by default; the spawn pool and Ray (seconds each: workers import cbfinc) are
# slow-marked, except Table I on the pool, which covers abandoning tasks in flight on a kill
SLOW = pytest.mark.slow


@pytest.fixture
def backend(request) -> ExecutorSettings:
    """The executor named by the test's parameter."""
    if request.param == "ray":
        return request.getfixturevalue("ray_instance")
    return {"in-process": SERIAL, "pool": POOL}[request.param]


ALL_SLOW = pytest.mark.parametrize("backend", ["in-process", pytest.param("pool", marks=SLOW),
                                               pytest.param("ray", marks=SLOW)],
                                   indirect=True)


class KilledError(Exception):
    """Stands in for the signal that killed a run."""


def kill_appends_after(monkeypatch, k: int) -> None:
    """Make the k+1-th JSONL append write half its line and raise :class:`KilledError`."""
    real = files.JsonlAppender.append
    calls = []

    def append(self, record):
        if len(calls) == k:
            self._fh.write(json.dumps(record)[:20])
            self._fh.flush()
            raise KilledError
        calls.append(1)
        real(self, record)

    monkeypatch.setattr(files.JsonlAppender, "append", append)


# ---------------------------------------------------------------------- the executor itself
def _run(keys, settings, **kw) -> dict:
    got: dict = {}
    try:
        run_job(Job(jobs.square, jobs.set_offset, (kw.pop("offset", 5),)), keys,
                lambda k, r: got.__setitem__(k, r), settings, progress=False, **kw)
    finally:
        os.environ.pop(jobs.OFFSET, None)  # set in this process by the in-process runs
    return got


def test_executor_settings_validate():
    for kw, msg in (({"backend": "dask"}, "executor: must be one of local, ray"),
                    ({"workers": 0}, "workers: must be an integer >= 1"),
                    ({"workers": True}, "workers: must be an integer >= 1"),
                    ({"address": "auto"}, "address: only used by the ray executor")):
        with pytest.raises(InvalidInputError, match=msg):
            ExecutorSettings(**kw)


def test_ray_missing_is_one_line(monkeypatch, tmp_path, problem_dir, capsys):  # noqa: F811
    monkeypatch.setitem(sys.modules, "ray", None)  # makes `import ray` fail
    with pytest.raises(InvalidInputError, match=r"pip install 'cbfinc\[ray\]'"):
        ExecutorSettings(backend="ray")
    argv = ["bench", "table1", "--robots", "magician", "--difficulties", "easy", "--methods",
            "rrt-line", "--seeds", "0", "--limit", "1", "--problem-dir", str(problem_dir),
            "--out", str(tmp_path / "t"), "--executor", "ray", "--quiet"]
    assert cli.main(argv) == 2
    # cbfinc's own output: a Ray instance still alive from an earlier test may add its log lines
    ours = [line for line in capsys.readouterr().err.strip().splitlines()
            if not line.startswith(("\x1b[36m(", "(pid="))]
    err = "\n".join(ours)
    assert len(ours) == 1 and "pip install 'cbfinc[ray]'" in err
    assert not (tmp_path / "t" / "rows.jsonl").exists()


def test_default_path_never_imports_ray():
    code = ("import sys; from cbfinc.infra.executor import ExecutorSettings, Job, run_job;"
            "import cbfinc.experiments.table1, cbfinc.experiments.problem_sets, cbfinc.cli;"
            "import cbfinc.cbf.collect;"
            "got = [];"
            "run_job(Job(abs), [-1, -2], lambda k, r: got.append(r), "
            "ExecutorSettings(workers=1), progress=False);"
            "assert got == [1, 2], got; assert 'ray' not in sys.modules, 'ray imported'")
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[1] / "src")}
    subprocess.run([sys.executable, "-c", code], check=True, env=env, timeout=120)


@pytest.mark.parametrize("settings", [SERIAL, POOL], ids=["in-process", "pool"])
def test_run_job_local(settings):
    with pytest.raises(InvalidInputError, match="^x: must not be 13, got 13$"):
        _run(range(10, 16), settings)
    with pytest.raises(InvalidInputError, match="^offset: must be >= 0, got -1$"):
        _run(range(3), settings, offset=-1)
    got = _run(range(6), settings)
    assert got == {x: {"x": x, "y": x * x, "offset": 5} for x in range(6)}
    # an endless stream of keys with a stop condition: stops, no more than it was given
    seen: dict = {}
    n = run_job(Job(jobs.square, jobs.set_offset, (0,)), iter(range(10**9)),
                lambda k, r: seen.__setitem__(k, r), settings, progress=False,
                stop=lambda: len(seen) >= 4)
    assert n == len(seen) == 4


def test_run_job_ray(ray_instance):
    assert _run(range(6), ray_instance) == {x: {"x": x, "y": x * x, "offset": 5}
                                            for x in range(6)}
    with pytest.raises(InvalidInputError, match="^x: must not be 13, got 13$"):
        _run(range(10, 16), ray_instance)
    with pytest.raises(InvalidInputError, match="^offset: must be >= 0, got -1$"):
        _run(range(3), ray_instance, offset=-1)
    with pytest.raises(InvalidInputError, match="workers: must be at most the Ray cluster's"):
        _run(range(3), ExecutorSettings(backend="ray", workers=64))


def test_ray_actors_see_the_projects_environment(ray_instance, monkeypatch):
    # a robot folder registered by --robot FOLDER travels as CBFINC_ROBOT_FOLDERS: the actors
    # of a running Ray instance must see it as the local pool's workers do
    monkeypatch.setenv(jobs.FORWARDED, "/some/robot/folder")
    seen: dict = {}
    run_job(Job(jobs.forwarded), range(2), seen.__setitem__, ray_instance, progress=False)
    assert seen == {x: {"x": x, "env": "/some/robot/folder"} for x in range(2)}


# ---------------------------------------------------------------------- the lock
def test_lock_refuses_a_live_owner_and_takes_over_a_stale_one(tmp_path):
    out = tmp_path / "run"
    with folder_lock(out) as lock:
        owner = json.loads(lock.path.read_text())
        assert owner["pid"] == os.getpid() and owner["host"] == socket.gethostname()
        with pytest.raises(OutputLockedError) as info:
            folder_lock(out).acquire()
        msg = str(info.value)
        assert "\n" not in msg and f"pid {os.getpid()} on host {socket.gethostname()}" in msg
        assert f"delete {lock.path}" in msg
    assert not (out / "cbfinc.lock").exists()  # released

    # a dead process on this host: stale, taken over
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    files.write_json(out / "cbfinc.lock", {"format": "cbfinc.lock", "version": 1,
                                           "pid": dead.pid, "host": socket.gethostname()})
    with folder_lock(out) as lock:
        assert json.loads(lock.path.read_text())["pid"] == os.getpid()

    # another host cannot be checked: never taken over
    files.write_json(out / "cbfinc.lock", {"format": "cbfinc.lock", "version": 1,
                                           "pid": dead.pid, "host": "elsewhere.example"})
    with pytest.raises(OutputLockedError, match="on host elsewhere.example"):
        OutputLock(out / "cbfinc.lock").acquire()
    (out / "cbfinc.lock").write_text("{torn")
    with pytest.raises(OutputLockedError, match="unreadable lock file"):
        OutputLock(out / "cbfinc.lock").acquire()


def test_cli_second_run_exits_2(tmp_path, problem_dir, capsys):  # noqa: F811
    out = tmp_path / "t"
    # a live owner: this test's parent process (pytest's own pid is alive too)
    files.write_json(out / "cbfinc.lock", {"format": "cbfinc.lock", "version": 1,
                                           "pid": os.getppid(), "host": socket.gethostname(),
                                           "started_utc": "2026-01-01T00:00:00+00:00"})
    argv = ["bench", "table1", "--robots", "magician", "--difficulties", "easy", "--methods",
            "rrt-line", "--seeds", "0", "--limit", "1", "--workers", "1", "--problem-dir",
            str(problem_dir), "--out", str(out), "--quiet"]
    assert cli.main(argv) == 2
    # cbfinc's own output: a Ray instance still alive from an earlier test may add its log lines
    ours = [line for line in capsys.readouterr().err.strip().splitlines()
            if not line.startswith(("\x1b[36m(", "(pid="))]
    err = "\n".join(ours)
    assert len(ours) == 1 and f"in use by another run (pid {os.getppid()}" in err
    assert "delete" in err and not (out / "rows.jsonl").exists()
    for cmd in (["collect", "--robot", "magician", "--out", str(out / "d.npz"), "--scenes", "1",
                 "--workers", "1", "--quiet"],):
        files.write_json(out / "d.npz.shards" / "cbfinc.lock",
                         {"pid": os.getppid(), "host": socket.gethostname()})
        assert cli.main(cmd) == 2
        assert "in use by another run" in capsys.readouterr().err


# ---------------------------------------------------------------------- Table I
def _t1(problem_dir: Path, **kw) -> Table1Settings:  # noqa: F811
    return Table1Settings(robots=("magician",), difficulties=("easy",), methods=("rrt-line",),
                          seeds=(0, 1), limit=3, problem_dir=str(problem_dir), **kw)


def _no_timing(rows: list[dict]) -> list[dict]:
    """The rows without :data:`TIMING_FIELDS` (explicitly: the clock differs between runs)."""
    return [{k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in rows]


@pytest.fixture(scope="module")
def table_reference(problem_dir, tmp_path_factory):  # noqa: F811
    """An uninterrupted in-process run: 3 problems x 2 seeds."""
    run = run_table1(_t1(problem_dir), tmp_path_factory.mktemp("ref"), progress=False,
                     executor=SERIAL)
    assert run.n_new == 6
    return run


@pytest.mark.parametrize("backend", ["in-process", "pool", pytest.param("ray", marks=SLOW)],
                         indirect=True)
def test_table1_kill_and_resume(problem_dir, table_reference, backend, tmp_path,  # noqa: F811
                                monkeypatch):
    out = tmp_path / "t1"
    with monkeypatch.context() as m:
        kill_appends_after(m, 2)
        with pytest.raises(KilledError):
            run_table1(_t1(problem_dir), out, progress=False, executor=backend)
    assert not (out / "cbfinc.lock").exists()  # a failed run releases its lock
    assert len(read_rows(out / "rows.jsonl")) == 2  # the torn third line is not a row
    again = run_table1(_t1(problem_dir), out, progress=False, executor=backend)
    assert (again.n_skipped, again.n_new) == (2, 4)
    ref = table_reference.rows
    assert _no_timing(again.rows) == _no_timing(ref)
    # the stored file too: sorted by trial, line for line
    stored = [json.loads(x) for x in (out / "rows.jsonl").read_text().splitlines()]
    assert _no_timing(stored) == _no_timing(ref)


def test_ray_table_matches_local_pool(problem_dir, ray_instance, tmp_path):  # noqa: F811
    local = run_table1(_t1(problem_dir), tmp_path / "local", progress=False, executor=POOL)
    ray_run = run_table1(_t1(problem_dir), tmp_path / "ray", progress=False,
                         executor=ray_instance)
    assert ray_run.n_new == local.n_new == 6
    assert _no_timing(ray_run.rows) == _no_timing(local.rows)
    # timing fields were measured, not copied: they are what the comparison leaves out
    assert all(r["wall_time"] > 0 for r in ray_run.rows)


# ---------------------------------------------------------------------- problem sets
def _gen(out: Path, executor: ExecutorSettings):
    settings = GenerationSettings("magician", max_sample_attempts=50,
                                  bitstar=BitStarSettings(max_checks=600))
    return generate_problem_sets(
        "magician", n_easy=3, n_hard=1, executor=executor, out_dir=out, seed=100,
        thresholds=Thresholds(60, 600), settings=settings, checkpoint=out / "ck.jsonl",
        figure="", progress=False)


def _strip_times(rec: dict) -> dict:
    return {k: v for k, v in rec.items() if k not in ("time_s", "bitstar_time_s")}


@pytest.fixture(scope="module")
def problems_reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("gen_ref")
    return _gen(out, SERIAL), read_checkpoint(out / "ck.jsonl")


@ALL_SLOW
def test_problem_generation_kill_and_resume(problems_reference, backend, tmp_path,
                                            monkeypatch):
    ref_sets, ref_records = problems_reference
    out = tmp_path / "gen"
    with monkeypatch.context() as m:
        kill_appends_after(m, 3)  # the header and two candidates
        with pytest.raises(KilledError):
            _gen(out, backend)
    assert len(read_checkpoint(out / "ck.jsonl")) == 2
    sets = _gen(out, backend)
    for d in ("easy", "hard"):
        assert list(sets[d]) == list(ref_sets[d])
        assert files.read_bytes(out / f"magician_{d}.npz", "set")  # written
    records = read_checkpoint(out / "ck.jsonl")
    raw = [json.loads(x)["index"] for x in (out / "ck.jsonl").read_text().splitlines()[1:]]
    assert raw == sorted(set(raw))  # nothing graded twice, stored by index
    for i, rec in records.items():
        if i in ref_records:
            assert _strip_times(rec) == _strip_times(ref_records[i])
    assert set(range(sets["easy"].meta["candidates"]["graded"])) <= set(records)


# ---------------------------------------------------------------------- collection
TINY = CollectSettings(n_scenes=4, samples_per_scene=20, rollouts_per_scene=1, rollout_steps=5)


def _same_dataset(a, b) -> None:
    for name in ("q", "obs", "obs_grad", "label", "scene_id", "source"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and np.array_equal(x, y), name
    assert a.meta == b.meta


@pytest.fixture(scope="module")
def collect_reference(tmp_path_factory):
    return collect_dataset("magician", TINY, tmp_path_factory.mktemp("c") / "ref.npz",
                           executor=SERIAL, progress=False)


@ALL_SLOW
def test_collect_kill_and_resume(collect_reference, backend, tmp_path, monkeypatch):
    out = tmp_path / "d.npz"
    real, saved = collect._save_shard, []

    def save(path, arrays):
        if len(saved) == 2:
            raise KilledError
        saved.append(path)
        real(path, arrays)

    with monkeypatch.context() as m:
        m.setattr(collect, "_save_shard", save)
        with pytest.raises(KilledError):
            collect_dataset("magician", TINY, out, executor=backend, progress=False)
    shards = sorted((tmp_path / "d.npz.shards").glob("scene_*.npz"))
    assert len(shards) == 2 and not out.exists()
    ds = collect_dataset("magician", TINY, out, executor=backend, progress=False)
    _same_dataset(ds, collect_reference)
    from cbfinc.cbf.dataset import CbfDataset

    _same_dataset(CbfDataset.load(out), collect_reference)


def test_collect_redoes_a_damaged_shard_and_refuses_a_damaged_manifest(collect_reference,
                                                                       tmp_path):
    out = tmp_path / "d.npz"
    collect_dataset("magician", TINY, out, executor=SERIAL, progress=False)
    shard = tmp_path / "d.npz.shards" / "scene_00001.npz"
    shard.write_bytes(shard.read_bytes()[:100])  # a copy cut short
    with pytest.warns(UserWarning, match="scene_00001.npz.*collecting scene 1 again"):
        ds = collect_dataset("magician", TINY, out, executor=SERIAL, progress=False)
    _same_dataset(ds, collect_reference)
    manifest = tmp_path / "d.npz.shards" / "manifest.json"
    manifest.write_text(manifest.read_text()[:30])
    with pytest.raises(FileFormatError, match="collect manifest .*manifest.json: not valid JSON"):
        collect_dataset("magician", TINY, out, executor=SERIAL, progress=False)
    files.write_json(manifest, {"robot": "magician", "settings": {"n_scenes": 9}})
    with pytest.raises(InvalidInputError, match="holds shards of another collection"):
        collect_dataset("magician", TINY, out, executor=SERIAL, progress=False)
    assert issubclass(OutputLockedError, CbfincError)


def test_cli_executor_options_are_checked(tmp_path, capsys):
    for argv in (["collect", "--robot", "magician", "--out", str(tmp_path / "d.npz"),
                  "--address", "HOST:6379", "--quiet"],
                 ["bench", "table1", "--out", str(tmp_path / "t"), "--workers", "0"],
                 ["problems", "generate", "--robot", "magician", "--workers", "0",
                  "--out", str(tmp_path / "p")]):
        assert cli.main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and ("address: only used by the ray executor" in err
                                         or "--workers: must be an integer in [1, 256], got 0"
                                         in err), err
    assert not any(tmp_path.iterdir())  # refused before anything was written
