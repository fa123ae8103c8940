"""The Dask backend against a real cluster: bit-identity with the local backends, a worker
killed mid-evaluation, an unreachable scheduler, a training run resumed after the cluster died.

A ``dask scheduler`` and ``dask worker`` processes are started on 127.0.0.1 (the scheduler on a
port the operating system picks, published through its scheduler file); every process is killed
when its fixture or test ends, whatever happened.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("distributed")

from hopper.config import load_config
from hopper.controllers import RaibertController
from hopper.evaluate.backends import Backend, SerialBackend
from hopper.evaluate.dask_backend import ClusterError, DaskBackend
from hopper.initial_conditions import sample_starts
from hopper.integrate import simulate
from hopper.objective import ObjectiveConfig, Task
from hopper.train import train
from hopper.weights import load_weights

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "configs" / "smoke.toml"
# The smoke recipe on a 9-3-2 network with short simplex stages: every stage runs, in seconds.
TRAIN_OVERRIDES = [
    "network.n_hidden=3",
    "eval.n=5",
    "simplex_loose.max_iterations=10",
    "simplex_strict.max_iterations=3",
    "run.checkpoint_seconds=0.5",
]
STARTUP_TIMEOUT = 60.0  # [s] for a process to come up on a busy two-core machine


def _env() -> dict[str, str]:
    # One thread per worker process (the backend runs one simulation thread per worker).
    return {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}


def _kill(procs: list[subprocess.Popen[bytes]]) -> None:
    for p in procs:
        if p.poll() is None:
            p.kill()
    for p in procs:
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:  # pragma: no cover - a process that ignores SIGKILL
            pass


class Cluster:
    """A scheduler and its workers as child processes of the test."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.tmp.mkdir(parents=True, exist_ok=True)
        self.scheduler_file = tmp / "scheduler.json"
        self.workers: dict[str, subprocess.Popen[bytes]] = {}
        self._logs: list[object] = []
        self.scheduler = self._spawn(
            "scheduler",
            [
                "distributed.cli.dask_scheduler",
                "--host", "127.0.0.1",
                "--port", "0",  # the operating system picks a free port
                "--no-dashboard",
                "--dashboard-address", "127.0.0.1:0",  # its HTTP pages: a free port too
                "--scheduler-file", str(self.scheduler_file),
            ],
        )  # fmt: skip
        self.address = self._wait_for_address()

    def _spawn(self, name: str, args: list[str]) -> subprocess.Popen[bytes]:
        log = open(self.tmp / f"{name}.log", "wb")
        self._logs.append(log)
        return subprocess.Popen(
            [sys.executable, "-m", *args],
            stdout=log,
            stderr=subprocess.STDOUT,
            env=_env(),
            cwd=self.tmp,
        )

    def _wait_for_address(self) -> str:
        t0 = time.monotonic()
        while time.monotonic() - t0 < STARTUP_TIMEOUT:
            if self.scheduler.poll() is not None:
                raise RuntimeError(f"dask scheduler exited: {self.log('scheduler')}")
            try:
                return str(json.loads(self.scheduler_file.read_text())["address"])
            except (OSError, ValueError, KeyError):
                time.sleep(0.05)
        raise RuntimeError("dask scheduler did not start in time")

    def add_worker(self, name: str) -> subprocess.Popen[bytes]:
        proc = self._spawn(
            name,
            [
                "distributed.cli.dask_worker", self.address,
                "--name", name,
                "--nthreads", "1",
                "--no-nanny",  # the process killed below is the worker itself
                "--no-dashboard",
                "--host", "127.0.0.1",
                "--death-timeout", "30",  # never outlive the scheduler for long
                "--local-directory", str(self.tmp / name),
            ],
        )  # fmt: skip
        self.workers[name] = proc
        return proc

    def log(self, name: str) -> str:
        try:
            return (self.tmp / f"{name}.log").read_text()[-2000:]
        except OSError:
            return ""

    def close(self) -> None:
        _kill([*self.workers.values(), self.scheduler])
        for log in self._logs:
            log.close()  # type: ignore[attr-defined]


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Cluster]:
    c = Cluster(tmp_path_factory.mktemp("dask"))
    try:
        c.add_worker("w0")
        c.add_worker("w1")
        yield c
    finally:
        c.close()


@pytest.fixture(scope="module")
def backend(cluster: Cluster) -> Iterator[DaskBackend]:
    with DaskBackend(cluster.address, workers=2, connect_timeout=STARTUP_TIMEOUT) as b:
        yield b


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _population(n_starts: int, P: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    _, _, X = sample_starts(n_starts, rng, None)
    W = rng.normal(0.0, 0.3, size=(P, ObjectiveConfig().spec.n_params))
    return X, W


def _scheduler_keys(b: DaskBackend, prefix: str) -> list[str]:
    def keys(dask_scheduler) -> list[str]:  # type: ignore[no-untyped-def]
        return [str(k) for k in dask_scheduler.tasks if str(k).startswith(prefix)]

    return list(b.client.run_on_scheduler(keys))


# --------------------------------------------------------------------------- bit-identity


def test_evaluation_through_the_cluster_is_bit_identical(backend: DaskBackend) -> None:
    assert isinstance(backend, Backend)
    assert backend.workers == 2 and not backend.owned
    X, W = _population(30, 5, seed=1)
    serial = SerialBackend()
    for T in (0.5, 0.75):  # the training loop's pattern: same starts, growing horizon
        task = Task(X, T)
        M = backend.evaluate_matrix(task, W)
        assert M.shape == (5, 30)
        np.testing.assert_array_equal(M, serial.evaluate_matrix(task, W))
        np.testing.assert_array_equal(backend.evaluate(task, W), serial.evaluate(task, W))
    # The starts went to the cluster once for both horizons: one task-data key.
    assert len(_scheduler_keys(backend, "hopper-task-")) == 1
    # One candidate, more candidates than starts, one start: other cuts, same bits.
    for Xs, Ws in ((X, W[:1]), (X[:3], np.repeat(W, 4, axis=0)), (X[:1], W)):
        task = Task(Xs, 0.5)
        np.testing.assert_array_equal(backend.evaluate(task, Ws), serial.evaluate(task, Ws))


def test_plain_simulations_through_the_cluster_are_bit_identical(backend: DaskBackend) -> None:
    X, _ = _population(70, 1, seed=2)
    ctrl = RaibertController()
    a = backend.simulate(X, ctrl, dt=5e-4, horizon=1.0, record_every=200)
    b = simulate(X, ctrl, dt=5e-4, horizon=1.0, record_every=200)
    for name in ("t_fall", "fell", "cause", "reward_plain", "reward_shaped", "min_body_height",
                 "final_state", "final_mode", "trajectory", "times"):  # fmt: skip
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert (a.dt, a.horizon) == (b.dt, b.horizon)


def test_wrong_population_is_rejected(backend: DaskBackend) -> None:
    X, W = _population(4, 2, seed=3)
    with pytest.raises(ValueError, match="W has shape"):
        backend.evaluate(Task(X, 0.5), W[:, :10])


# --------------------------------------------------------------------------- a short training


@pytest.fixture(scope="module")
def local_training(tmp_path_factory: pytest.TempPathFactory) -> np.ndarray:
    cfg = load_config(SMOKE, TRAIN_OVERRIDES)
    with SerialBackend() as serial:
        res = train(cfg, tmp_path_factory.mktemp("train-serial"), backend=serial)
    return res.weights


def test_training_through_the_cluster_matches_the_local_run(
    backend: DaskBackend, local_training: np.ndarray, tmp_path: Path
) -> None:
    cfg = load_config(SMOKE, TRAIN_OVERRIDES)
    res = train(cfg, tmp_path / "dask", backend=backend)
    np.testing.assert_array_equal(res.weights, local_training)
    w, _, _ = load_weights(tmp_path / "dask" / "learned.npz")
    np.testing.assert_array_equal(w, local_training)


# --------------------------------------------------------------------------- faults


def test_unreachable_scheduler_fails_within_the_timeout() -> None:
    port = _free_port()  # nothing listens there
    t0 = time.monotonic()
    with pytest.raises(ClusterError) as info:
        DaskBackend(f"tcp://127.0.0.1:{port}", connect_timeout=3.0)
    assert time.monotonic() - t0 < 15.0
    msg = str(info.value)
    assert f"127.0.0.1:{port}" in msg and "connect_timeout=3 s" in msg
    assert isinstance(info.value, ConnectionError)


def test_silent_server_fails_within_the_timeout() -> None:
    # A server that accepts the connection and never answers: distributed's own timeout does
    # not cover its handshake, the backend's deadline does.
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)
    port = srv.getsockname()[1]
    held: list[socket.socket] = []
    stop = threading.Event()

    def accept() -> None:
        srv.settimeout(0.2)
        while not stop.is_set():
            try:
                held.append(srv.accept()[0])
            except OSError:
                continue

    th = threading.Thread(target=accept, daemon=True)
    th.start()
    try:
        t0 = time.monotonic()
        with pytest.raises(ClusterError, match=f"127.0.0.1:{port}"):
            DaskBackend(f"127.0.0.1:{port}", connect_timeout=2.0)
        assert time.monotonic() - t0 < 15.0
    finally:
        stop.set()
        th.join(5)
        for s in held:
            s.close()
        srv.close()


def test_bad_arguments_are_named() -> None:
    with pytest.raises(ValueError, match="scheduler=''"):
        DaskBackend("")
    with pytest.raises(ValueError, match="workers=0"):
        DaskBackend(workers=0)
    with pytest.raises(ValueError, match="connect_timeout=-1"):
        DaskBackend("tcp://127.0.0.1:1", connect_timeout=-1)


def test_too_few_workers_fail_within_the_timeout(cluster: Cluster) -> None:
    t0 = time.monotonic()
    with pytest.raises(ClusterError, match="dask worker"):
        DaskBackend(cluster.address, workers=5, connect_timeout=2.0, warm_up=False)
    assert time.monotonic() - t0 < 15.0


def test_worker_killed_mid_evaluation_loses_nothing(cluster: Cluster, backend: DaskBackend) -> None:
    victim = cluster.add_worker("victim")
    backend.client.wait_for_workers(3, timeout=STARTUP_TIMEOUT)
    info = backend.client.scheduler_info(n_workers=-1)["workers"]
    (victim_addr,) = [a for a, w in info.items() if w.get("name") == "victim"]
    # Enough work that the victim is busy when it dies: 480 trajectories in 16 items.
    X, W = _population(30, 16, seed=4)
    task = Task(X, 1.0)
    killed: dict[str, float] = {}

    def kill_when_busy() -> None:
        t0 = time.monotonic()
        while time.monotonic() - t0 < STARTUP_TIMEOUT:
            if backend.client.processing(workers=[victim_addr]).get(victim_addr):
                time.sleep(0.1)  # let it get into its item
                busy = backend.client.processing(workers=[victim_addr]).get(victim_addr)
                victim.send_signal(signal.SIGKILL)
                killed["at"] = time.monotonic()
                killed["busy"] = len(busy or ())
                return
            time.sleep(0.01)

    chunk, backend.chunk_size = backend.chunk_size, 8
    killer = threading.Thread(target=kill_when_busy, daemon=True)
    try:
        killer.start()
        M = backend.evaluate_matrix(task, W)
        done = time.monotonic()
    finally:
        backend.chunk_size = chunk
        killer.join(10)
        _kill([victim])
    assert "at" in killed and killed["at"] < done, "the worker was not killed mid-evaluation"
    assert killed["busy"] > 0, "the worker had no work item when it was killed"
    assert victim.returncode == -signal.SIGKILL
    np.testing.assert_array_equal(M, SerialBackend().evaluate_matrix(task, W))


def test_training_resumes_after_the_cluster_died(
    tmp_path: Path, local_training: np.ndarray
) -> None:
    cfg = load_config(SMOKE, TRAIN_OVERRIDES)
    out = tmp_path / "run"
    c = Cluster(tmp_path / "cluster")
    try:
        c.add_worker("w0")
        b = DaskBackend(c.address, connect_timeout=STARTUP_TIMEOUT)
        killed: dict[str, float] = {}

        def kill_scheduler_mid_run() -> None:
            # Once a stage past the first simplex has been checkpointed, the cluster goes down.
            pointer = out / "checkpoint" / "latest.json"
            t0 = time.monotonic()
            while time.monotonic() - t0 < STARTUP_TIMEOUT:
                try:
                    d = json.loads(pointer.read_text())["dir"]
                    state = json.loads((out / "checkpoint" / d / "state.json").read_text())
                    if state["counters"]["stage_index"] >= 3:
                        c.scheduler.send_signal(signal.SIGKILL)
                        killed["at"] = time.monotonic()
                        return
                except (OSError, ValueError, KeyError):
                    pass
                time.sleep(0.005)

        killer = threading.Thread(target=kill_scheduler_mid_run, daemon=True)
        killer.start()
        try:
            with pytest.raises(ClusterError):
                train(cfg, out, backend=b)
            raised = time.monotonic()
        finally:
            killer.join(10)
            b.close()
        assert "at" in killed and raised - killed["at"] < 30.0
    finally:
        c.close()
    # The cluster is gone; the run resumes from its checkpoint (here in this process).
    with SerialBackend() as serial:
        res = train(cfg, out, resume=True, backend=serial)
    np.testing.assert_array_equal(res.weights, local_training)


# --------------------------------------------------------------------------- a local cluster


@pytest.mark.slow
def test_local_cluster_is_owned_and_shut_down() -> None:
    X, W = _population(12, 3, seed=5)
    task = Task(X, 0.5)
    with DaskBackend(workers=1) as b:
        assert b.owned and b.workers == 1
        address = b.address
        np.testing.assert_array_equal(b.evaluate(task, W), SerialBackend().evaluate(task, W))
    with pytest.raises(ClusterError):
        DaskBackend(address, connect_timeout=2.0)
