"""The Ray executor on a real two-node Ray cluster on this machine (no mocks), and reproduce's
SAC trainings as its tasks.

The module's fixtures start a head (``ray start --head``) and a second node (``ray start
--address``) on the loopback interface (:data:`HOST`), 1 CPU each, with free ports and a
private temporary directory, so that they neither meet nor disturb another Ray on the machine.
At the end they stop exactly the processes they started: each ``ray start --block`` leads its
own process group and stops its processes on SIGINT; SIGKILL to the group if it does not. Never
``ray stop``, which stops every Ray of the user.

The cluster runs with token authentication (``RAY_AUTH_MODE=token``, the default from Ray 2.61,
which refuses ``ray start`` without a token), as a lab's cluster should: a fresh token of its own
goes to both nodes and to this process (``RAY_AUTH_TOKEN``, which Ray reads before its token
file), set before this process first loads Ray, so that nothing in ``~/.ray`` is read or written.

Ray is part of the ``test`` extra, so a missing Ray fails these tests rather than skipping them.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

import contact_skills
from contact_skills.core.demonstration import Demonstration
from contact_skills.core.extras import MissingExtra
from contact_skills.dmp import ContactDMP
from contact_skills.experiments import Settings
from contact_skills.runtime import EpisodeRecord, FixedStiffness, TrialResult, run_trials
from contact_skills.runtime.engines import make_executor
from contact_skills.runtime.executor import ProcessExecutor
from contact_skills.runtime.ray_executor import RayExecutor
from contact_skills.sim.mujoco_panda import SimulatedPanda
from contact_skills.tasks import peg_in_hole as P
from contact_skills.tasks.teacher import GuidingPlan, record_demonstration

TASK = P.PegInHole()
PAPER = FixedStiffness(P.STIFFNESS)
TRIALS = [0, 1]
HOST = "127.0.0.2"
"""The cluster's address: loopback, but not 127.0.0.1, which Ray replaces by the machine's
outward address (``ray._private.services.resolve_ip_for_localhost``)."""
RAY = shutil.which("ray") or str(Path(sys.executable).with_name("ray"))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind((HOST, 0))
        return s.getsockname()[1]


def _start(args: list[str], log: Path, env: dict[str, str]) -> subprocess.Popen:
    """``ray start ... --block`` as the leader of a new process group."""
    with open(log, "wb") as out:
        return subprocess.Popen([RAY, "start", "--block", *args], stdout=out,
                                stderr=subprocess.STDOUT, env=env, start_new_session=True)


def _node_args(tmp: Path) -> list[str]:
    """Options every node of the cluster gets: loopback, 1 CPU, a small object store, ports
    of its own (the dashboard agent's default is fixed, and two nodes share this machine)."""
    return [f"--node-ip-address={HOST}", "--num-cpus=1", "--object-store-memory=100000000",
            f"--temp-dir={tmp}", f"--dashboard-agent-listen-port={_free_port()}",
            "--disable-usage-stats"]


def _stop(procs: list[subprocess.Popen]) -> list[int]:
    """Stop each node as Ctrl-C stops ``ray start --block`` (SIGINT: it stops the processes it
    started; SIGTERM it ignores), the second node first; SIGKILL to a group that does not end.
    Returns the group members still alive (not zombies) after all that."""
    for p in reversed(procs):  # together: each took up to its whole wait alone (20 s)
        p.send_signal(signal.SIGINT)
    deadline = time.monotonic() + 8
    for p in reversed(procs):
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            _signal_group(p.pid, signal.SIGKILL)
            p.wait()
    deadline = time.monotonic() + 10
    while (left := [pid for p in procs for pid in _group_members(p.pid)]) and (
            time.monotonic() < deadline):
        time.sleep(0.2)
    for p in procs:
        _signal_group(p.pid, signal.SIGKILL)
    return left


def _signal_group(pgid: int, sig: int) -> None:
    try:
        os.killpg(pgid, sig)
    except ProcessLookupError:
        pass


def _group_members(pgid: int) -> list[int]:
    """Live (not zombie) processes of process group ``pgid``."""
    out = subprocess.run(["ps", "-eo", "pid=,pgid=,stat="], capture_output=True,
                         text=True).stdout
    return [int(pid) for pid, g, stat in (line.split() for line in out.splitlines())
            if int(g) == pgid and not stat.startswith("Z")]


@pytest.fixture(scope="module")
def nodes():
    """The address of a two-node cluster being started (module docstring); it boots while the
    other fixtures work, and is stopped at the end of the module."""
    tmp = Path(tempfile.mkdtemp(prefix="rayt", dir="/tmp"))  # short: Ray's socket paths
    src = str(Path(contact_skills.__file__).resolve().parent.parent)
    auth = {"RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": secrets.token_hex(16)}
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [src, *filter(None, os.environ.get("PYTHONPATH", "").split(os.pathsep))]),
        "RAY_USAGE_STATS_ENABLED": "0", **auth}
    env.pop("RAY_ADDRESS", None)
    port = _free_port()
    with pytest.MonkeyPatch.context() as mp:
        for name, value in auth.items():
            mp.setenv(name, value)
        procs = [_start(["--head", f"--port={port}", "--include-dashboard=false",
                         *_node_args(tmp)], tmp / "head.log", env)]
        try:
            _wait_for_port(port, procs[0], tmp / "head.log")
            procs.append(_start([f"--address={HOST}:{port}", *_node_args(tmp)],
                                tmp / "node.log", env))
            yield f"{HOST}:{port}", procs[1], tmp / "node.log"
        finally:
            left = _stop(procs)
            shutil.rmtree(tmp, ignore_errors=True)
            assert not left, f"Ray processes left running: {left}"


@pytest.fixture(scope="module")
def cluster(nodes):
    """``(address, executor)``: a :class:`RayExecutor` connected to the cluster once both nodes
    have joined."""
    address, second, log = nodes
    executor = RayExecutor(address)
    try:
        deadline = time.monotonic() + 90
        while executor.cpus() < 2:
            if time.monotonic() > deadline or second.poll() is not None:
                raise RuntimeError(f"the second node did not join:\n{log.read_text()[-3000:]}")
            time.sleep(0.2)
        yield address, executor
    finally:
        executor.close()


def _wait_for_port(port: int, proc: subprocess.Popen, log: Path, timeout: float = 90) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"ray start --head exited:\n{log.read_text()[-3000:]}")
        with socket.socket() as s:
            if s.connect_ex((HOST, port)) == 0:
                return
        time.sleep(0.2)
    raise RuntimeError(f"the head did not open port {port}:\n{log.read_text()[-3000:]}")


@pytest.fixture(scope="module")
def demo(nodes) -> Demonstration:
    """The first 7.5 s of the simulated teacher's peg-in-hole demonstration: the approach and
    the first second of contact (from 6.4 s), for short trials that still touch the hole.
    Recorded while the cluster boots."""
    par = TASK.params
    robot = SimulatedPanda(P.build_spec(par), seed=0, n_substeps=P.N_SUBSTEPS)
    p0, q0 = P.start_pose(par)
    robot.reset_to_pose(p0, q0)
    plan = GuidingPlan.from_waypoints(p0, q0, P.demonstration_waypoints(par),
                                      np.random.default_rng(0))
    d = record_demonstration(robot, plan, task=P.NAME)
    n = int(round(7.5 * d.sample_rate))
    return Demonstration(t=d.t[:n], positions=d.positions[:n], quaternions=d.quaternions[:n],
                         wrenches=d.wrenches[:n], task=d.task, source=d.source,
                         sample_rate=d.sample_rate)


@pytest.fixture(scope="module")
def dmp(demo) -> ContactDMP:
    """A 100-basis fit of :func:`demo`."""
    return ContactDMP.fit(demo, 100)


@pytest.fixture(scope="module")
def pool(dmp) -> list[TrialResult]:
    """Trials 0 and 1 of seed 5 on the process pool, run before the cluster's fixture connects this
    process to Ray (a forked pool worker must not inherit Ray's client threads)."""
    return run_trials(TASK, dmp, PAPER, TRIALS, seed=5, workers=ProcessExecutor(2))


def assert_identical(a: TrialResult, b: TrialResult) -> None:
    """Every field of two trial results equal, every record array bit for bit."""
    assert (a.trial, a.seed, a.outcome, a.reason, a.success, a.info, a.verdict) == (
        b.trial, b.seed, b.outcome, b.reason, b.success, b.info, b.verdict)
    assert a.record.meta == b.record.meta
    for name in EpisodeRecord.ARRAYS:
        x, y = getattr(a.record, name), getattr(b.record, name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        assert x.tobytes() == y.tobytes(), name  # bitwise, NaN included


def _where(job: int) -> tuple[int, str, int]:
    """A job of 0.2 s that says where it ran: ``(job, Ray node id, worker pid)``."""
    import ray

    time.sleep(0.2)
    return job, ray.get_runtime_context().get_node_id(), os.getpid()


def test_trials_on_the_cluster_are_the_process_pool_s_bit_for_bit(dmp, pool, cluster):
    _, executor = cluster
    seen: list[int] = []
    on_ray = run_trials(TASK, dmp, PAPER, TRIALS, seed=5, workers=executor,
                        on_result=lambda r: seen.append(r.trial))
    assert [r.trial for r in on_ray] == TRIALS and sorted(seen) == TRIALS
    for a, b in zip(pool, on_ray, strict=True):
        assert_identical(a, b)
        assert b.record.p.flags.writeable  # an ordinary array, not a view into Ray's store
    assert pool[0].record.p.tobytes() != pool[1].record.p.tobytes()  # the trials differ
    assert max(np.abs(r.record.wrench[:, 2]).max() for r in pool) > 2.0  # and touch the hole


@pytest.fixture
def by_value():
    """This module's functions pickled by value, so that Ray's workers can run them (they
    cannot import a test module)."""
    import ray

    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    yield
    ray.cloudpickle.unregister_pickle_by_value(sys.modules[__name__])


def _nap(seconds: float) -> float:
    """``seconds`` of a Python loop, as a trial's control loop is (a cancelled task is
    interrupted between two bytecodes, so a single long ``time.sleep`` would outlast it)."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        time.sleep(0.01)
    return seconds


def test_jobs_spread_over_both_nodes_and_workers_are_reused(cluster, by_value):
    _, executor = cluster
    where = sorted(executor.imap_unordered(_where, range(8)))
    assert [w[0] for w in where] == list(range(8))
    assert len({w[1] for w in where}) == 2  # both nodes ran jobs
    # one worker process per CPU: a worker imports, loads the JIT cache, once for many jobs
    assert len({w[2] for w in where}) <= 3


def test_an_interrupted_run_leaves_no_task_behind(cluster, by_value):
    _, executor = cluster
    results = executor.imap_unordered(_nap, [0.1, 60.0, 60.0, 60.0])
    assert next(results) == 0.1
    t0 = time.monotonic()
    results.close()  # as a Ctrl-C in the consumer would: the three long jobs are cancelled
    assert sorted(executor.imap_unordered(_nap, [0.1, 0.2])) == [0.1, 0.2]
    assert time.monotonic() - t0 < 30  # both CPUs free again, not after the 60 s jobs


def test_a_failing_job_raises_its_error_in_the_driver(cluster):
    _, executor = cluster
    with pytest.raises(ValueError, match="invalid literal"):
        list(executor.imap_unordered(int, ["1", "two"]))
    assert sorted(executor.imap_unordered(int, ["2", "1"])) == [1, 2]  # still usable


def test_make_executor_builds_ray_by_name_and_rejects_bad_combinations(cluster):
    address, _ = cluster
    ray_executor = make_executor(3, engine="ray")
    assert isinstance(ray_executor, RayExecutor) and ray_executor.address is None
    assert ray_executor.num_cpus == 3
    at = make_executor(1, engine="ray", address=address)
    assert at.address == address and at.num_cpus is None
    with pytest.raises(ValueError, match="unknown executor 'dask'"):
        make_executor(2, engine="dask")
    with pytest.raises(ValueError, match="needs the Ray executor"):
        make_executor(2, address=address)
    with pytest.raises(ValueError, match="has its own"):
        RayExecutor(address, num_cpus=2)
    with pytest.raises(ValueError, match="must not be empty"):
        RayExecutor(" ")


def test_a_driver_without_the_cluster_s_token_is_refused_with_a_clear_error(cluster, tmp_path):
    """A driver that has no token (none in its environment, none in its ``~/.ray``) cannot use
    the cluster, and says why rather than hanging."""
    address, _ = cluster
    env = {k: v for k, v in os.environ.items() if k not in ("RAY_AUTH_TOKEN", "RAY_ADDRESS")}
    env["HOME"] = str(tmp_path)
    code = ("from contact_skills.runtime.ray_executor import RayExecutor\n"
            f"RayExecutor({address!r}).cpus()\n")
    t0 = time.monotonic()
    run = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=120)
    assert run.returncode != 0 and time.monotonic() - t0 < 120
    assert "token" in run.stderr.lower() and address in run.stderr


def test_a_dead_address_fails_at_once_with_a_clear_error():
    t0 = time.monotonic()
    dead = f"{HOST}:{_free_port()}"
    with pytest.raises(ConnectionError, match=f"no Ray cluster answers at {dead}"):
        RayExecutor(dead).cpus()
    assert time.monotonic() - t0 < 10
    with pytest.raises(ValueError, match="HOST:PORT"):
        RayExecutor("head-node").cpus()


def test_a_missing_ray_names_the_extra(monkeypatch):
    from contact_skills.runtime import ray_executor

    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    with pytest.raises(MissingExtra, match=r'pip install -e "\.\[ray\]"'):
        ray_executor.import_ray()


def test_execute_on_the_cluster_stores_the_episodes_a_local_run_stores(cluster, demo, dmp,
                                                                       tmp_path):
    from typer.testing import CliRunner

    from contact_skills.cli.app import app
    from contact_skills.storage.store import Store

    address, _ = cluster
    db = tmp_path / "cs.db"
    with Store(db) as store:
        dmp_id = store.add_dmp(dmp, store.add_demonstration(demo))
    runs = {}
    # serial in this process: a forked pool worker must not inherit this process's Ray client
    for name, extra in (("local", []), ("ray", ["--executor", "ray", "--ray-address", address])):
        result = CliRunner().invoke(app, ["execute", "--dmp", str(dmp_id), "--stiffness",
                                          "600,13", "--trials", "2", "--seed", "3", "--db",
                                          str(db), "--condition", name, "--json", *extra])
        assert result.exit_code == 0, result.stderr
        runs[name] = json.loads(result.stdout)
    assert runs["ray"]["executor"] == "ray" and runs["ray"]["ray_address"] == address
    with Store(db) as store:
        local, ray_ = ([store.get_episode(i, with_arrays=False) for i in runs[k]["episode_ids"]]
                       for k in ("local", "ray"))
    assert [e.trial for e in ray_] == [0, 1]
    for a, b in zip(local, ray_, strict=True):
        assert a.id != b.id and a.record_hash == b.record_hash  # the full 1 kHz arrays' hash
        assert (a.outcome, a.reason, a.success) == (b.outcome, b.reason, b.success)


@pytest.mark.parametrize("args, words", [
    (["--ray-address", "127.0.0.2:1"], ("--ray-address", "--executor ray")),
    (["--executor", "dask"], ("--executor", "'dask'", "processes, ray")),
])
def test_execute_rejects_bad_executor_options_before_any_work(tmp_path, args, words):
    from typer.testing import CliRunner

    from contact_skills.cli.app import app

    db = tmp_path / "none.db"
    result = CliRunner().invoke(app, ["execute", "--dmp", "1", "--stiffness", "600,13",
                                      "--db", str(db), *args])
    assert result.exit_code != 0
    assert all(w in result.stderr for w in words), result.stderr
    assert not db.exists()


@pytest.mark.parametrize("args, words", [
    (["--executor", "ray"], ("--seeds",)),
    (["--seeds", "1,1"], ("--seeds", "distinct")),
    (["--seeds", "1,2", "--resume", "3"], ("--resume",)),
])
def test_train_rejects_bad_seed_options_before_any_work(tmp_path, args, words):
    from typer.testing import CliRunner

    from contact_skills.cli.app import app

    db = tmp_path / "none.db"
    result = CliRunner().invoke(app, ["train", "--db", str(db), *args])
    assert result.exit_code != 0
    assert all(w in result.stderr for w in words), result.stderr
    assert not db.exists()


@pytest.mark.slow
def test_train_seeds_run_as_ray_tasks_and_register_in_the_store(cluster, tmp_path):
    """Two short SAC runs at once on the cluster (about 30 s: torch and SB3 start in each
    worker)."""
    from contact_skills.rl.train import train_seeds
    from contact_skills.storage.store import Store

    _, executor = cluster
    db = tmp_path / "cs.db"
    Store(db).close()
    done = []
    runs = train_seeds("peg-in-hole", None, [4, 2], tmp_path / "runs", db=db, workers=executor,
                       on_run=lambda info: done.append(info.run_dir.name), steps=30,
                       checkpoint_every=30, threads=1)
    assert [r.run_dir.name for r in runs] == ["seed4", "seed2"] and sorted(done) == [
        "seed2", "seed4"]
    with Store(db) as store:
        stored = {r["id"]: r for r in store.list_training_runs()}
        for seed, r in zip([4, 2], runs, strict=True):
            assert r.steps == 30 and r.checkpoint.exists()
            assert stored[r.run_id]["config"]["seed"] == seed
            assert stored[r.run_id]["status"] == "finished"
            assert store.latest_checkpoint(r.run_id)["step"] == 30


# --- reproduce's SAC trainings as Ray tasks -------------------------------------------------

SAC = Settings.quick_mode(demo_seeds=(0,), sac_steps=150, sac_seeds=(1, 11))
"""Two strip trainings of 150 steps (one episode, 50 learning steps), seeds 1 and 11; seed 1's
is resumed from its checkpoint of step 100 (:func:`stopped_run`)."""
SAC_LABEL = "in the background: SAC training on adhesive-strip, seed {} (env steps)"


def _stored_runs(db):
    """Per training seed: the run's status, learning curve, and each checkpoint's step and
    policy parameters (the bytes of every tensor)."""
    import io
    import zipfile

    import torch

    from contact_skills.storage.store import Store

    out = {}
    with Store(db) as store:
        for run in store.list_training_runs():
            weights = []
            for c in store.list_checkpoints(run["id"]):
                with zipfile.ZipFile(c["path"]) as z:
                    state = torch.load(io.BytesIO(z.read("policy.pth")), weights_only=True)
                weights.append((c["step"], {k: v.numpy().tobytes() for k, v in state.items()}))
            out[run["config"]["seed"]] = (run["status"], store.learning_curve(run["id"]),
                                          weights)
    return out


@pytest.fixture(scope="module")
def stopped_run(nodes, tmp_path_factory):
    """``(store, DMPs as the DMP stage gives them, run directory)``: the strip's DMP and seed 1's
    run stopped at its checkpoint of step 100, trained here without an environment process (no
    fork of this process, which Ray's threads run in)."""
    from contact_skills.experiments.dmps import demonstrations, fitted_dmp, sac_dmp
    from contact_skills.experiments.settings import STRIP, quiet
    from contact_skills.rl.train import train
    from contact_skills.storage.store import Store

    settings, root = SAC, tmp_path_factory.mktemp("trainings")
    db = root / "stopped.db"
    with Store(db) as store:
        [demo_id] = demonstrations(store, [(STRIP, 0, None)], 1, quiet)
        dmp_id, _ = fitted_dmp(store, demo_id, settings.strip_basis, quiet)
        dmps = {STRIP: {"dmps": {str(settings.strip_basis): {"dmp_id": dmp_id}}}}

        def stop(info):
            if "checkpoint" in info:
                raise KeyboardInterrupt

        with pytest.raises(KeyboardInterrupt):
            train(STRIP, sac_dmp(dmps, settings, STRIP), steps=settings.sac_steps, seed=1,
                  run_dir=root / "seed1", store=store, checkpoint_every=100, progress=stop,
                  env_kwargs={"wrench_cutoff": settings.wrench_cutoff}, subprocess=False,
                  threads=1)
        [run] = store.list_training_runs()
        assert run["status"] == "interrupted" and store.latest_checkpoint(run["id"])["step"] == 100
    shutil.copytree(root / "seed1", root / "seed1-stopped")
    return db, dmps, root / "seed1"


def test_reproduce_s_trainings_on_the_cluster_store_the_process_path_s_bit_for_bit(
        cluster, stopped_run, tmp_path):
    """The trainings as Ray tasks (:class:`BackgroundTraining` with the cluster's executor),
    from the same store: the learning curves and every checkpoint's policy of the process path
    (the background process), for a run resumed from a checkpoint and a new one. Left once the
    first has finished, the block cancels the second's task and keeps the first, which the next
    run reuses."""
    from dataclasses import replace

    import torch  # noqa: F401  (loaded: the process path's process comes from the forkserver)

    from contact_skills.experiments.background_trainings import BackgroundTraining

    _, executor = cluster
    stopped, dmps, run_dir = stopped_run
    settings = SAC
    expected_db = tmp_path / "processes.db"
    shutil.copyfile(stopped, expected_db)
    with BackgroundTraining(expected_db, dmps, settings, tmp_path / "runs-p") as training:
        training.wait()
    expected = _stored_runs(expected_db)
    shutil.rmtree(run_dir)  # as it was stopped again: the resumed run trains into it
    shutil.copytree(run_dir.with_name("seed1-stopped"), run_dir)

    db = tmp_path / "ray.db"
    shutil.copyfile(stopped, db)
    seen = []
    with BackgroundTraining(db, dmps, settings, tmp_path / "runs",
                            lambda *call: seen.append(call), executor=executor):
        deadline = time.monotonic() + 120
        while (SAC_LABEL.format(1), 150, 150) not in seen:
            assert time.monotonic() < deadline, seen
            time.sleep(0.2)
        t0 = time.monotonic()
    assert time.monotonic() - t0 < 15  # seed 11's task cancelled, not waited for
    assert (SAC_LABEL.format(11), 150, 150) not in seen
    partial = _stored_runs(db)
    assert set(partial) == {1} and partial[1][0] == "finished"

    with BackgroundTraining(db, dmps, replace(settings, concurrent_trainings=2),
                            tmp_path / "runs", executor=executor) as training:
        training.wait()
    assert len(training.reused) == 1 and training.reused[0] > 0 and len(training.hosts) == 1
    on_ray = _stored_runs(db)
    assert set(on_ray) == set(expected) == {1, 11}
    for seed in (1, 11):
        (status, curve, weights), (status_p, curve_p, weights_p) = on_ray[seed], expected[seed]
        assert status == status_p == "finished" and len(curve["ret"]) >= 1
        for key in curve:
            assert np.array_equal(curve[key], curve_p[key]), (seed, key)
        assert [s for s, _ in weights] == [s for s, _ in weights_p] == (
            [100, 150] if seed == 1 else [150])
        assert weights == weights_p, seed
    assert expected[1][2][0] != expected[1][2][1]  # the resumed run learned after step 100

    with BackgroundTraining(db, dmps, settings, tmp_path / "runs",
                            executor=executor) as training:  # nothing left to train
        training.wait()
    assert len(training.reused) == 2 and training.hosts == []
