"""The executors behind ``--executor process|ray``: every item exactly once, a worker killed
mid-item is replaced and its item re-run and reported, a raising run is an error row, and the
same seeds give the same evaluation and the same datasets on the process pool and on Ray."""

from __future__ import annotations

import hashlib
import importlib.util
import json
import multiprocessing as mp
import os
import signal
import subprocess
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import pytest

from agpt.eval import cli
from agpt.eval.runner import run_all
from agpt.executors import (
    Done,
    Executor,
    ExecutorError,
    ProcessExecutor,
    RayExecutor,
    make_executor,
    pool_start_method,
)
from agpt.progress import JobProgress

pytestmark = pytest.mark.sim

NO_RAY = "the scale extra is not installed (pip install 'agpt[scale]'): Ray executor not tested"


def _square(x: int) -> int:
    return x * x


def _fails(x: int) -> int:
    if x == 2:
        raise ValueError("item two is broken")
    return x


def _victim(item: tuple[int, str]) -> int:
    """Item 1 parks its worker the first time (pid in a marker file) until the test kills it."""
    x, marker = item
    if x == 1 and not os.path.exists(marker):
        with open(marker + ".tmp", "w") as f:
            f.write(str(os.getpid()))
        os.replace(marker + ".tmp", marker)
        time.sleep(60)
    return x * 10


def _kill_when_parked(marker: Path, stop: threading.Event) -> threading.Thread:
    def kill() -> None:
        while not stop.is_set():
            if marker.exists():
                os.kill(int(marker.read_text()), signal.SIGKILL)
                return
            time.sleep(0.05)

    t = threading.Thread(target=kill, daemon=True)
    t.start()
    return t


class RayProcess:
    """Ray runs in a process of its own, never in the test process: a forked child of a process
    that has loaded Ray dies in Ray's gRPC destructors (SIGSEGV) or hangs in them, so every
    test after a Ray test that forked a pool failed or passed by chance. Test bodies (module
    functions) are sent to one spawned process that holds a local ``ray.init(num_cpus=2)``."""

    def __init__(self) -> None:
        self._pool = ProcessPoolExecutor(1, mp_context=mp.get_context("spawn"))

    def call(self, fn: Callable[..., Any], *args: Any) -> Any:
        return self._pool.submit(_in_ray, fn, *args).result()

    def close(self) -> None:
        try:
            self._pool.submit(_ray_shutdown).result(timeout=120)
        finally:
            self._pool.shutdown()


def _in_ray(fn: Callable[..., Any], *args: Any) -> Any:
    """In the Ray process: start Ray once, run ``fn``; an assertion comes back with its
    traceback (the test process sees only the pickled exception)."""
    import ray

    if not ray.is_initialized():
        ray.init(num_cpus=2, include_dashboard=False, object_store_memory=200 * 2**20)
        # the test module is not importable on Ray's workers: its functions travel by value
        ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    try:
        return fn(*args)
    except AssertionError:
        raise AssertionError("in the Ray process:\n" + traceback.format_exc()) from None


def _ray_shutdown() -> None:
    import ray

    ray.shutdown()


@pytest.fixture(scope="module")
def ray_process() -> Iterator[RayProcess]:
    if importlib.util.find_spec("ray") is None:
        pytest.skip(NO_RAY)
    rp = RayProcess()
    yield rp
    rp.close()


def _with_ray_executor(body: Callable[..., Any], *args: Any) -> Any:
    with RayExecutor() as ex:
        return body(ex, *args)


@pytest.fixture(params=["process", "ray"])
def on_executor(request: pytest.FixtureRequest) -> Callable[..., Any]:
    """``on_executor(body, *args)`` runs ``body(executor, *args)``: a forked process pool here,
    or a RayExecutor in the Ray process."""
    if request.param == "process":
        return lambda body, *args: body(ProcessExecutor(2, start_method="fork"), *args)
    rp: RayProcess = request.getfixturevalue("ray_process")
    return lambda body, *args: rp.call(_with_ray_executor, body, *args)


def _every_item_exactly_once(executor: Executor) -> None:
    items = list(range(9))
    done = list(executor.run(_square, items, order=items[::-1]))
    assert sorted(d.index for d in done) == items
    assert all(d.value == d.index**2 and d.attempts == 1 for d in done)
    assert list(executor.map(_square, items)) == [i * i for i in items]


def test_every_item_exactly_once_in_either_order(on_executor: Callable[..., Any]) -> None:
    on_executor(_every_item_exactly_once)


def _killed_worker(executor: Executor, tmp_path: Path) -> None:
    marker = tmp_path / "parked"
    stop = threading.Event()
    killer = _kill_when_parked(marker, stop)
    try:
        done: list[Done[int]] = list(executor.run(_victim, [(i, str(marker)) for i in range(6)]))
    finally:
        stop.set()
        killer.join(5)
    assert sorted(d.index for d in done) == list(range(6))  # none lost, none twice
    assert all(d.value == d.index * 10 for d in done)
    by_index = {d.index: d for d in done}
    assert by_index[1].attempts == 2  # reported: the item was started twice
    if executor.name == "ray":
        assert sum(d.attempts > 1 for d in done) == 1  # only the killed task is re-run


def test_a_killed_worker_is_replaced_and_its_item_rerun(
    on_executor: Callable[..., Any], tmp_path: Path
) -> None:
    on_executor(_killed_worker, tmp_path)


def _raising_item(executor: Executor) -> None:
    with pytest.raises(ValueError, match="item two is broken"):
        list(executor.run(_fails, list(range(5))))


def test_a_raising_item_reaches_the_caller(on_executor: Callable[..., Any]) -> None:
    on_executor(_raising_item)


def test_retries_are_reported_in_the_progress_lines(capsys: pytest.CaptureFixture[str]) -> None:
    bar = JobProgress(2, "eval", bar=False, stream=sys.stdout)
    bar.run_result(1, 2, {"key": "a", "outcome": "held"})
    bar.run_result(2, 2, {"key": "b", "error": "ValueError: x", "attempts": 2})
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("eval 1/2 ") and out[0].endswith("a: held")
    assert "errors 1" in out[1] and "ERROR ValueError: x" in out[1] and "attempt 2" in out[1]
    assert (bar.errors, bar.retried) == (1, 1)
    quiet = JobProgress(1, "eval", quiet=True, stream=sys.stdout)
    quiet.update("a", "held")
    assert capsys.readouterr().out == ""


def test_bad_executor_options_are_clear_errors() -> None:
    with pytest.raises(ExecutorError, match="--ray-address needs --executor ray"):
        make_executor("process", ray_address="auto")
    with pytest.raises(ExecutorError, match="unknown executor"):
        make_executor("dask")


def _raising_run(executor: Executor, tmp_path: Path) -> None:
    from agpt.eval.protocol import pour_spec
    from agpt.sim.catalog import load_builtin_objects

    obj = load_builtin_objects("test")["perfume"]
    good = pour_spec(obj, "no_adapt", 0, rate_g_s=60.0, full_hold_s=0.3)
    bad = pour_spec(obj, "grip_law", 0, rate_g_s=60.0, models_dir=str(tmp_path / "none"))
    rows = run_all([good, bad], executor=executor)
    assert [r["key"] for r in rows] == [good.key(), bad.key()]
    assert "error" not in rows[0] and "error" in rows[1]


def test_a_raising_run_is_an_error_row(on_executor: Callable[..., Any], tmp_path: Path) -> None:
    on_executor(_raising_run, tmp_path)


def _my_ray_workers_running_a_task() -> list[int]:
    """Ray workers started by this test process (its descendants) busy in a task."""

    def parent(pid: int) -> int:
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
        except OSError:
            return 0
        return int(stat.rsplit(")", 1)[1].split()[1])

    found = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            busy = (d / "cmdline").read_bytes().startswith(b"ray::_apply")  # executors._apply
        except OSError:
            continue
        pid = int(d.name)
        while busy and pid > 1:
            pid = parent(pid)
            if pid == os.getpid():
                found.append(int(d.name))
                break
    return found


def _ray_worker_killed_mid_run() -> None:
    from agpt.eval.protocol import pour_spec
    from agpt.sim.catalog import load_builtin_objects

    objs = load_builtin_objects("test")
    specs = [  # Table I pours of about a second each, long enough to be killed inside
        pour_spec(objs[name], c, 0, rate_g_s=20.0)
        for name in ("wine_bottle", "perfume")
        for c in ("no_adapt", "grip_law")
    ]
    killed: list[int] = []
    stop = threading.Event()

    def kill_one_busy_worker() -> None:
        while not stop.is_set() and not killed:
            busy = _my_ray_workers_running_a_task()
            if busy:
                time.sleep(0.3)  # well inside the run, past its start
                if busy[0] in _my_ray_workers_running_a_task():
                    os.kill(busy[0], signal.SIGKILL)
                    killed.append(busy[0])
            time.sleep(0.05)

    killer = threading.Thread(target=kill_one_busy_worker, daemon=True)
    killer.start()
    bar = JobProgress(len(specs), "eval", quiet=True)
    try:
        with RayExecutor() as ex:
            rows = run_all(specs, executor=ex, progress=bar.run_result)
    finally:
        stop.set()
        killer.join(5)
    assert killed, "no busy Ray worker was found to kill"
    assert [r["key"] for r in rows] == [s.key() for s in specs]  # none lost, none twice
    assert all("error" not in r for r in rows), rows
    assert bar.retried == sum(r.get("attempts", 1) > 1 for r in rows) == 1
    assert bar.done == len(specs)


def test_evaluation_runs_survive_a_killed_ray_worker(ray_process: RayProcess) -> None:
    ray_process.call(_ray_worker_killed_mid_run)


# -- same seeds, same results ---------------------------------------------------------------------
TIMING = {"wall_s"}


def _figures(path: Path) -> dict[str, Any]:
    data = json.loads((path / "results.json").read_text())
    for r in data["runs"]:
        for k in TIMING:
            r.pop(k, None)
    meta = data.pop("meta")
    data["runs_meta"] = (meta["runs"], meta["errors"], meta["sim_s"], meta["retried_runs"])
    return data


def _evaluation_on_both(tmp_path: Path) -> None:
    args = [
        "run",
        "--object",
        "perfume",
        "--seeds",
        "1",
        "--suite-seeds",
        "1",
        "--cases",
        "pull_impulse_2w",
        "--controllers",
        "no_adapt,grip_law",
        "--pour-rate",
        "60",
        "--jobs",
        "2",
        "--quiet",
    ]
    assert cli.main([*args, "--out", str(tmp_path / "p")]) == 0
    assert cli.main([*args, "--out", str(tmp_path / "r"), "--executor", "ray"]) == 0
    p, r = _figures(tmp_path / "p"), _figures(tmp_path / "r")
    assert len(p["runs"]) == 4 and all("error" not in x for x in p["runs"])
    assert p == r
    meta = json.loads((tmp_path / "r" / "results.json").read_text())["meta"]
    assert meta["executor"].startswith("ray")


def test_evaluation_on_ray_equals_the_process_pool(ray_process: RayProcess, tmp_path: Path) -> None:
    ray_process.call(_evaluation_on_both, tmp_path)


def _row_hashes(out: Path) -> dict[str, list[str]]:
    from agpt.data.dataset import SETS
    from agpt.data.reader import read_log

    hashes = {}
    for name in (*SETS, "episodes"):
        table = read_log(out / name).table
        hashes[name] = [
            hashlib.sha256(repr(sorted(row.items())).encode()).hexdigest()
            for row in table.to_pylist()
        ]
    return hashes


def _datasets_on_both(tmp_path: Path) -> None:
    from agpt.demo.datasets import DatasetConfig, build_datasets

    cfg = DatasetConfig(n_trials=6, seed=3)
    with ProcessExecutor(2, start_method="fork") as pool:
        build_datasets(tmp_path / "p", cfg, workers=2, executor=pool)
    with RayExecutor() as ray_ex:
        build_datasets(tmp_path / "r", cfg, workers=2, executor=ray_ex)
    p, r = _row_hashes(tmp_path / "p"), _row_hashes(tmp_path / "r")
    assert all(len(v) > 0 for v in p.values())
    assert p == r


def test_datasets_on_ray_equal_the_process_pool(ray_process: RayProcess, tmp_path: Path) -> None:
    ray_process.call(_datasets_on_both, tmp_path)


# -- never a fork after Ray; workers end with their parent ----------------------------------------
def _ray_in_worker(_: int) -> bool:
    return "ray" in sys.modules


def _pools_spawn_once_ray_is_loaded() -> tuple[str, list[bool]]:
    pool = ProcessExecutor(2, start_method="fork")
    return pool.start_method, list(pool.map(_ray_in_worker, list(range(4))))


def test_no_pool_forks_in_a_process_that_loaded_ray(ray_process: RayProcess) -> None:
    # A forked worker would carry the parent's Ray (in sys.modules, its gRPC threads gone).
    method, ray_in_workers = ray_process.call(_pools_spawn_once_ray_is_loaded)
    assert method == "spawn"
    assert ray_in_workers == [False] * 4
    assert pool_start_method("fork") == "fork"  # this process never loaded Ray
    assert "ray" not in sys.modules, "a test loaded Ray into the test process"


PARKED_POOL = """
import os, sys, time
from agpt.executors import ProcessExecutor

def park(x):
    # One write of the whole line: the two workers share the pipe, and print's text and its
    # newline went out as two writes that could interleave (two pids on one line).
    os.write(1, (str(os.getpid()) + chr(10)).encode())
    time.sleep(600)
    return x

if __name__ == "__main__":
    list(ProcessExecutor(2, start_method=sys.argv[1]).run(park, [0, 1]))
"""


def _gone(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return True
    return stat.rsplit(")", 1)[1].split()[0] in ("Z", "X")  # a zombie has ended


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("start_method", ["spawn", "fork"])
def test_workers_end_when_their_parent_is_killed(tmp_path: Path, start_method: str) -> None:
    script = tmp_path / "parked_pool.py"
    script.write_text(PARKED_POOL)
    parent = subprocess.Popen(
        [sys.executable, str(script), start_method], stdout=subprocess.PIPE, text=True
    )
    try:
        assert parent.stdout is not None
        workers = [int(parent.stdout.readline()) for _ in range(2)]
        parent.kill()  # SIGKILL: no handler, no atexit, no pool shutdown in the parent
        parent.wait(30)
        deadline = time.monotonic() + 60.0
        while not all(_gone(w) for w in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        alive = [w for w in workers if not _gone(w)]
    finally:
        parent.kill()
    for w in alive:
        os.kill(w, signal.SIGKILL)
    assert not alive, f"workers {alive} outlived their killed parent"


def _dagger_rollouts_on_both(tmp_path: Path) -> None:
    import numpy as np

    from agpt.core import MODELS_DIR
    from agpt.eval.dagger import DaggerConfig, plan, rollout

    objects = tmp_path / "one.toml"
    objects.write_text(
        '[water_bottle]\nshape = "cylinder"\nsize_mm = [55.0, 160.0]\nmass_g = 12.0\n'
        "capacity_g = 330.0\nfriction = 0.40\nwall_stiffness_n_per_mm = 1.2\n"
        "crush_force_n = 3.0\n"
    )
    cfg = DaggerConfig(objects=str(objects), cases=("pour", "pull_impulse_2w"))
    # Round 0's rollouts: the teacher drives the shipped learned grip's shell; a student
    # drives the same way with its own models directory.
    items = plan(cfg, 0, "learned_grip", str(MODELS_DIR), teacher_drives=True)
    with ProcessExecutor(2, start_method="fork") as pool:
        p = list(pool.map(rollout, items))
    with RayExecutor() as ray_ex:
        r = list(ray_ex.map(rollout, items))
    assert len(p) == len(r) == 2
    for a, b in zip(p, r, strict=True):
        assert "error" not in a["result"], a["result"]
        for key in ("x", "y", "segment", "keep", "anchor"):
            np.testing.assert_array_equal(a[key], b[key])
        assert np.isfinite(a["y"]).sum() > 100
        ra, rb = dict(a["result"]), dict(b["result"])
        ra.pop("wall_s", None), rb.pop("wall_s", None)
        assert ra == rb


def test_dagger_rollouts_on_ray_equal_the_process_pool(
    ray_process: RayProcess, tmp_path: Path
) -> None:
    ray_process.call(_dagger_rollouts_on_both, tmp_path)
