"""Bench: environment steps/s, learner updates/s, training steps/s: SB3's SAC, CrossQ, SBX.

Run from the repository root:  python bench/train_throughput.py [--task peg-in-hole]
[--env-steps 3000] [--updates 300] [--train-steps 3000] [--policy-period 100]
[--reference-steps 1500] [--sbx-python PATH] [--algos sac]
[--parts env,learner,reference,train] [--configs overlap1,overlap2,envs2,inproc2]
[--together] [--json]
(about 15 minutes on an idle 2-core machine; each learner added to ``--algos`` adds its share).
Exits non-zero if the 40k-step projection of SAC's default training misses the target.

``--algos`` chooses the learners of ``learner``, ``reference`` and ``train``: ``sac`` (the
paper's, :func:`contact_skills.rl.sac.make_sac`; the default) and ``crossq`` (sb3-contrib's
CrossQ with the paper's networks, :func:`contact_skills.rl.sac.make_crossq`; the ``crossq``
extra); ``--parts`` chooses the measurements (all by default) and ``--configs`` the training
configurations (``inproc1``, no overlap on one thread, only when asked). The learner comparison
(docs/results/2026-12-24-learner-comparison.md) is its first line's commands.

Four measurements in one run, on the same machine state:

- ``env``: :class:`contact_skills.rl.env.ContactSkillEnv` alone, in this process, random actions
  (uniform in ``[-1, 1]^6``, so the gain limiter and the damping update work every cycle), resets
  included: environment steps/s, and the reset cost per episode;
- ``learner``: each learner (the paper's SAC, :func:`contact_skills.rl.sac.make_sac`; CrossQ)
  doing gradient steps on a replay buffer filled with 10,000 random transitions of the right
  shape, with 1 and with 2 torch threads, the learners interleaved (5 rounds, the order reversed
  each round, so that a change of load on a shared machine falls on each alike): updates/s (and
  the floating-point operations per update, averaged over 3 updates: CrossQ updates its actor
  every third);
- ``reference``: a library's own ``SAC.learn`` with the paper's networks (3 x 256, ReLU,
  ``ent_coef = 0.05``) on a trivial environment of the same shapes (13 observations, 6 actions,
  200-step episodes, no physics), each in a fresh interpreter so that its thread settings hold:
  Stable-Baselines3 on one torch thread (the ceiling of any SB3 training here: the environment
  costs nothing), sb3-contrib's CrossQ with the same networks and ``ent_coef`` (``crossq`` in
  ``--algos``; CrossQ's defaults otherwise), and, where an interpreter with ``sbx-rl`` is found
  (this one, or ``--sbx-python``), SBX's JAX SAC on one and on two XLA threads, with one gradient
  step per step and with 8 gradient steps every 8 steps (the same updates per transition, fused into
  one compiled call);
- ``train``: :func:`contact_skills.rl.train.train` for ``--train-steps`` steps (a temporary run
  directory, checkpoints every 1,000 steps): the environment in a subprocess with the gradient
  steps overlapped with its simulation (1 torch thread, the default, and 2), two environments in
  subprocesses with two gradient steps per vector step (the same updates per transition), and
  the environment in this process (no overlap, 1 and 2 torch threads). Rate = steps between the
  first and the last checkpoint over their time (start-up, subprocess launch and the first 100
  random steps excluded). Each configuration runs for each learner of ``--algos``, one after
  another, or with ``--together`` all learners of a configuration at the same time (each in its own
  interpreter: the same machine state for all, each slower than alone; the ratio counts).

Learning curves (``--curves``, instead of the above): for each learner and each of
``--curve-seeds``, a fresh interpreter learns the trivial environment (``--curve-env trivial``,
one torch thread, the paper's hyper-parameters for ``--curve-steps`` steps) and after every
200-step episode runs one deterministic validation episode; the report is the curve, and the
steps and learning seconds (validation excluded) until the validation return first reaches
``--curve-threshold`` (default -2.0, i.e. mean ``|a|^2`` under 0.01; random actions score -400).
With ``--curve-env <task>`` it trains on the task instead (:func:`contact_skills.rl.train.train`,
the default overlap) and the success is the training episodes' rate over the last 10 reaching
``--curve-success`` (default 0.8): that is training success, not a held-out validation.

The projection for the paper's 40k steps is ``40,000 / rate``; target (issue 12): <= 10 minutes on
this 2-core machine. What bounds the rate is printed: the learner alone is the floor of an
overlapped run (``40,000 / updates per s``), and the reference says what the library reaches
with no environment at all. Last, the arithmetic floor: torch's ``FlopCounterMode`` counts the
floating-point operations of one gradient step of the paper's SAC at batch 256 (its matrix
products, forward and backward, as SB3 runs them), and ``matmul`` measures this core's rate on
the same 256 x 256 products (one thread), so that ``40,000 x flop / rate`` is the least time any
implementation of these updates needs on one core.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

TARGET_S = 600.0
PAPER_STEPS = 40_000


def bench_env(task: str, steps: int, policy_period: int) -> dict:
    from contact_skills.rl.env import ContactSkillEnv

    env = ContactSkillEnv(task, policy_period=policy_period, seed=0)
    rng = np.random.default_rng(0)
    env.reset()
    env.step(np.zeros(6, np.float32))  # compile
    n, episodes, t_reset = 0, 0, 0.0
    t0 = time.perf_counter()
    while n < steps:
        _, _, done, _, _ = env.step(rng.uniform(-1, 1, 6).astype(np.float32))
        n += 1
        if done:
            t = time.perf_counter()
            env.reset()
            t_reset += time.perf_counter() - t
            episodes += 1
    wall = time.perf_counter() - t0
    return {"steps_per_s": n / wall, "episodes": episodes,
            "reset_s": t_reset / max(episodes, 1), "steps": n}


def bench_learners(updates: int, threads: int, algos: tuple[str, ...], rounds: int = 5) -> list:
    """Each learner of ``algos`` doing ``updates`` gradient steps on its own buffer (module
    docstring), interleaved: ``rounds`` rounds of ``updates / rounds`` steps each, the order
    reversed every round, so that a change in the machine's load falls on all of them alike."""
    import gymnasium as gym
    import torch
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import DummyVecEnv
    from torch.utils.flop_counter import FlopCounterMode

    from contact_skills.rl.sac import make_learner

    torch.set_num_threads(threads)

    class Shape(gym.Env):
        observation_space = gym.spaces.Box(-1, 1, (13,), np.float32)
        action_space = gym.spaces.Box(-1, 1, (6,), np.float32)

        def reset(self, *, seed=None, options=None):
            return np.zeros(13, np.float32), {}

        def step(self, a):
            return np.zeros(13, np.float32), 0.0, False, False, {}

    models, flops = {}, {}
    for algo in algos:
        model = make_learner(algo, DummyVecEnv([Shape]), total_steps=PAPER_STEPS)
        rng = np.random.default_rng(0)
        for _ in range(10_000):
            model.replay_buffer.add(rng.uniform(-1, 1, (1, 13)), rng.uniform(-1, 1, (1, 13)),
                                    rng.uniform(-1, 1, (1, 6)), rng.normal(size=1), np.zeros(1),
                                    [{}])
        model.set_logger(configure(None, []))
        model._current_progress_remaining = 1.0
        model.train(gradient_steps=10, batch_size=model.batch_size)  # warm up
        with FlopCounterMode(display=False) as count:
            model.train(gradient_steps=3, batch_size=model.batch_size)
        models[algo], flops[algo] = model, count.get_total_flops() / 3 / 1e9
    spent = dict.fromkeys(algos, 0.0)
    chunk = max(1, updates // rounds)
    for r in range(rounds):
        for algo in (algos if r % 2 == 0 else algos[::-1]):
            t0 = time.perf_counter()
            models[algo].train(gradient_steps=chunk, batch_size=models[algo].batch_size)
            spent[algo] += time.perf_counter() - t0
    return [{"updates_per_s": chunk * rounds / spent[algo], "threads": threads, "algo": algo,
             "gflop_per_update": flops[algo]} for algo in algos]


BATCH = 256
"""SB3's SAC batch size (the paper keeps it)."""


def bench_matmul(seconds: float = 2.0) -> float:
    """GFLOP/s of this core on (256 x 256) @ (256 x 256) float32 products, one torch thread."""
    import torch

    torch.set_num_threads(1)
    a, b = torch.randn(BATCH, 256), torch.randn(256, 256)
    for _ in range(20):
        a @ b
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(50):
            a @ b
        n += 50
    return n * 2 * BATCH * 256 * 256 / (time.perf_counter() - t0) / 1e9


def reference(lib: str, steps: int, gradient_steps: int) -> float:
    """Steps/s of ``lib``'s (``"sb3"``, ``"crossq"`` or ``"sbx"``) own ``learn`` on a trivial
    environment (module docstring), in this interpreter: between step 500 and the last."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Marks(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.marks: list[tuple[float, int]] = []

        def _on_step(self) -> bool:
            if self.num_timesteps in (500, steps):
                self.marks.append((time.perf_counter(), self.num_timesteps))
            return True

    model = _library_model(lib, _trivial_env()(), seed=0, gradient_steps=gradient_steps)
    marks = Marks()
    model.learn(steps, callback=marks)
    (ta, sa), (tb, sb) = marks.marks
    return (sb - sa) / (tb - ta)


def _trivial_env():
    """The trivial environment's class (module docstring)."""
    import gymnasium as gym

    class Trivial(gym.Env):
        observation_space = gym.spaces.Box(-1, 1, (13,), np.float32)
        action_space = gym.spaces.Box(-1, 1, (6,), np.float32)

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            self.t = 0
            return np.zeros(13, np.float32), {}

        def step(self, a):
            self.t += 1
            return np.full(13, 0.1, np.float32), float(-np.sum(a ** 2)), self.t >= 200, False, {}

    return Trivial


def _library_model(lib: str, env, seed: int, gradient_steps: int = 1):
    """A library's own learner with the paper's networks and ``ent_coef`` on ``env``, its
    defaults otherwise (module docstring), on one torch thread for the torch ones."""
    if lib in ("sb3", "crossq"):
        import torch

        torch.set_num_threads(1)
        activation = torch.nn.ReLU
        if lib == "sb3":
            from stable_baselines3 import SAC as Learner
        else:
            from sb3_contrib import CrossQ as Learner
    else:
        import flax.linen as nn
        from sbx import SAC as Learner

        activation = nn.relu
    return Learner("MlpPolicy", env, ent_coef=0.05, seed=seed, train_freq=gradient_steps,
                   gradient_steps=gradient_steps, device="cpu" if lib != "sbx" else "auto",
                   policy_kwargs={"net_arch": {"pi": [256] * 3, "qf": [256] * 3},
                                  "activation_fn": activation})


def _sbx_python(given: str | None) -> str | None:
    """An interpreter that imports ``sbx``: ``given``, else this one, else ``None``."""
    for python in ([given] if given else [sys.executable]):
        ok = subprocess.run([python, "-c", "import sbx"], capture_output=True,
                            check=False).returncode == 0
        if ok:
            return python
    return None


ONE_THREAD = {"OMP_NUM_THREADS": "1",
              "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"}


def bench_reference(steps: int, sbx_python: str | None,
                    algos: tuple[str, ...] = ("sac",)) -> dict[str, float | None]:
    """Every reference configuration, each in a fresh interpreter (module docstring)."""
    one_thread = ONE_THREAD
    configs = [("SB3, 1 torch thread", sys.executable, "sb3", 1, one_thread)]
    if "crossq" in algos:
        configs += [("CrossQ (sb3-contrib), 1 torch thread", sys.executable, "crossq", 1,
                     one_thread)]
    if sbx_python:
        configs += [("SBX (JAX), 1 thread", sbx_python, "sbx", 1, one_thread),
                    ("SBX (JAX), 1 thread, 8 fused steps", sbx_python, "sbx", 8, one_thread),
                    ("SBX (JAX), 2 threads, 8 fused steps", sbx_python, "sbx", 8, {})]
    out: dict[str, float | None] = {}
    here = str(Path(__file__).resolve())
    for name, python, lib, g, env in configs:
        run = subprocess.run([python, here, "--reference-run", f"{lib},{steps},{g}"],
                             capture_output=True, text=True, env={**os.environ, **env}, check=False)
        lines = run.stdout.strip().splitlines()
        out[name] = float(lines[-1]) if run.returncode == 0 and lines else None
    if not sbx_python:
        out["SBX (JAX): no interpreter with sbx-rl (pip install sbx-rl, or --sbx-python)"] = None
    return out


def bench_train(task: str, steps: int, policy_period: int, in_subprocess: bool,
                threads: int | None, envs: int = 1, algo: str = "sac") -> dict:
    from contact_skills.rl.train import train

    marks: list[tuple[float, int]] = []

    def progress(d: dict) -> None:
        if "checkpoint" in d:
            marks.append((time.perf_counter(), d["step"]))

    with tempfile.TemporaryDirectory() as run_dir:
        t0 = time.perf_counter()
        info = train(task, steps=steps, run_dir=run_dir, checkpoint_every=1000, envs=envs,
                     env_kwargs={"policy_period": policy_period}, progress=progress,
                     subprocess=in_subprocess, threads=threads, algo=algo)
        wall = time.perf_counter() - t0
    (ta, sa), (tb, sb) = marks[0], marks[-1]
    return {"steps_per_s": (sb - sa) / (tb - ta), "wall_s": wall, "episodes": info.episodes,
            "subprocess": in_subprocess, "threads": threads, "envs": envs, "algo": algo}


def train_together(algos: tuple[str, ...], kwargs: dict) -> dict[str, dict]:
    """:func:`bench_train` of each learner at the same time, each in its own interpreter: the
    same machine state for all (on a shared machine, runs one after another can see different
    loads); each is slower than alone, the ratio is what counts."""
    here = str(Path(__file__).resolve())
    procs = {algo: subprocess.Popen([sys.executable, here, "--train-run",
                                     json.dumps({**kwargs, "algo": algo})],
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for algo in algos}
    out = {}
    for algo, proc in procs.items():
        stdout, stderr = proc.communicate()
        if proc.returncode != 0:
            raise RuntimeError(f"training {algo} failed:\n{stderr[-2000:]}")
        out[algo] = {**json.loads(stdout.strip().splitlines()[-1]), "together": True}
    return out


# --- learning curves -----------------------------------------------------------------------------


def curve_trivial(algo: str, seed: int, steps: int, threshold: float) -> dict:
    """One learner's learning curve on the trivial environment (module docstring), in this
    interpreter: ``(step, learning seconds, validation return)`` after every episode."""
    import torch
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv

    from contact_skills.rl.sac import make_learner

    torch.set_num_threads(1)
    trivial = _trivial_env()
    validation = trivial()

    def validate(model) -> float:
        obs, _ = validation.reset(seed=0)
        ret, done = 0.0, False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, r, done, _, _ = validation.step(action)
            ret += r
        return ret

    curve: list[tuple[int, float, float]] = []
    clock = {"learning": 0.0, "since": time.perf_counter()}

    class Validate(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps % 200 == 0:
                now = time.perf_counter()
                clock["learning"] += now - clock["since"]
                ret = validate(self.model)
                curve.append((int(self.num_timesteps), clock["learning"], ret))
                clock["since"] = time.perf_counter()
            return True

    model = make_learner(algo, DummyVecEnv([trivial]), total_steps=steps, seed=seed)
    clock["since"] = time.perf_counter()
    model.learn(steps, callback=Validate())
    hit = next(((s, t) for s, t, r in curve if r >= threshold), None)
    return {"algo": algo, "seed": seed, "curve": curve, "threshold": threshold,
            "steps_to_success": None if hit is None else hit[0],
            "seconds_to_success": None if hit is None else hit[1]}


def curve_task(task: str, algo: str, seed: int, steps: int, success: float,
               policy_period: int) -> dict:
    """One learner's training curve on ``task`` (module docstring): ``(step, seconds, rate of
    success over the last 10 episodes)`` after every episode."""
    from contact_skills.rl.train import train

    curve: list[tuple[int, float, float]] = []
    outcomes: list[int] = []
    t0 = time.perf_counter()

    def progress(d: dict) -> None:
        if "success" in d:
            outcomes.append(int(d["success"]))
            curve.append((int(d["step"]), time.perf_counter() - t0,
                          float(np.mean(outcomes[-10:]))))

    with tempfile.TemporaryDirectory() as run_dir:
        train(task, steps=steps, seed=seed, run_dir=run_dir, checkpoint_every=steps,
              env_kwargs={"policy_period": policy_period}, progress=progress, algo=algo)
    hit = next(((s, t)
                for (s, t, r), n in zip(curve, range(1, len(curve) + 1), strict=True)
                if n >= 10 and r >= success), None)
    return {"algo": algo, "seed": seed, "curve": curve, "threshold": success,
            "steps_to_success": None if hit is None else hit[0],
            "seconds_to_success": None if hit is None else hit[1]}


def bench_curves(env: str, algos: tuple[str, ...], seeds: list[int], steps: int,
                 threshold: float, success: float, policy_period: int) -> list[dict]:
    """Every (learner, seed) curve, each in a fresh interpreter, one after another."""
    here = str(Path(__file__).resolve())
    out = []
    for algo in algos:
        for seed in seeds:
            spec = json.dumps({"env": env, "algo": algo, "seed": seed, "steps": steps,
                               "threshold": threshold, "success": success,
                               "policy_period": policy_period})
            run = subprocess.run([sys.executable, here, "--curve-run", spec], capture_output=True,
                                 text=True, env={**os.environ, **ONE_THREAD}, check=False)
            if run.returncode != 0:
                raise RuntimeError(f"curve {algo} seed {seed} failed:\n{run.stderr[-2000:]}")
            out.append(json.loads(run.stdout.strip().splitlines()[-1]))
    return out


def _curve_run(spec: str) -> dict:
    c = json.loads(spec)
    if c["env"] == "trivial":
        return curve_trivial(c["algo"], c["seed"], c["steps"], c["threshold"])
    return curve_task(c["env"], c["algo"], c["seed"], c["steps"], c["success"],
                      c["policy_period"])


def print_curves(curves: list[dict], env: str) -> None:
    what = "validation return" if env == "trivial" else "training success (last 10)"
    print(f"learning curves on {env} ({what}; threshold {curves[0]['threshold']}):")
    for c in curves:
        reached = ("not reached" if c["steps_to_success"] is None else
                   f"reached at step {c['steps_to_success']} after "
                   f"{c['seconds_to_success']:.0f} s")
        last = c["curve"][-1] if c["curve"] else (0, 0.0, float("nan"))
        print(f"  {c['algo']} seed {c['seed']}: {reached}; last {what} {last[2]:.2f} at step "
              f"{last[0]} ({last[1]:.0f} s)")
    steps = sorted({s for c in curves for s, _, _ in c["curve"]})
    every = max(1, len(steps) // 10)
    shown = steps[every - 1::every]
    print("  step   " + "  ".join(f"{c['algo']}/{c['seed']:>2}".rjust(10) for c in curves))
    for s in shown:
        row = []
        for c in curves:
            vals = [r for st, _, r in c["curve"] if st <= s]
            row.append(f"{vals[-1]:10.2f}" if vals else " " * 10)
        print(f"  {s:6d} " + "  ".join(row))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--task", default="peg-in-hole")
    ap.add_argument("--env-steps", type=int, default=3000)
    ap.add_argument("--updates", type=int, default=300)
    ap.add_argument("--train-steps", type=int, default=3000)
    ap.add_argument("--policy-period", type=int, default=100)
    ap.add_argument("--reference-steps", type=int, default=1500)
    ap.add_argument("--sbx-python", default=None)
    ap.add_argument("--algos", default="sac",
                    help="learners to measure: sac and/or crossq (comma-separated)")
    ap.add_argument("--parts", default="env,learner,reference,train",
                    help="measurements to run (comma-separated)")
    ap.add_argument("--configs", default="overlap1,overlap2,envs2,inproc2",
                    help="training configurations (comma-separated): " + ", ".join(CONFIGS))
    ap.add_argument("--together", action="store_true",
                    help="train the learners of a configuration at the same time (docstring)")
    ap.add_argument("--curves", action="store_true", help="learning curves instead (docstring)")
    ap.add_argument("--curve-env", default="trivial")
    ap.add_argument("--curve-seeds", default="1,2,3")
    ap.add_argument("--curve-steps", type=int, default=3000)
    ap.add_argument("--curve-threshold", type=float, default=-2.0)
    ap.add_argument("--curve-success", type=float, default=0.8)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--reference-run", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--curve-run", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--train-run", default=None, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.train_run:  # a child of train_together
        print(json.dumps(bench_train(**json.loads(a.train_run))))
        return 0
    if a.reference_run:  # a child of bench_reference
        lib, steps, g = a.reference_run.split(",")
        print(reference(lib, int(steps), int(g)))
        return 0
    if a.curve_run:  # a child of bench_curves
        print(json.dumps(_curve_run(a.curve_run)))
        return 0
    algos = tuple(x for x in a.algos.split(",") if x)
    parts = set(a.parts.split(","))
    if a.curves:
        curves = bench_curves(a.curve_env, algos, [int(x) for x in a.curve_seeds.split(",")],
                              a.curve_steps, a.curve_threshold, a.curve_success,
                              a.policy_period)
        if a.json:
            print(json.dumps({"curves": curves}, indent=1))
        else:
            print_curves(curves, a.curve_env)
        return 0
    if "train" in parts and a.train_steps < 2100:
        ap.error("--train-steps must be at least 2100 (two checkpoints after the random start)")

    log = (lambda *x: None) if a.json else (lambda *x: print("  ...", *x, flush=True))
    env = bench_env(a.task, a.env_steps, a.policy_period) if "env" in parts else None
    log("env", env)
    learners = ([lr for t in (1, 2) for lr in bench_learners(a.updates, t, algos)]
                if "learner" in parts else [])
    log("learner", learners)
    gflops = bench_matmul()
    log("matmul GFLOP/s", gflops)
    refs = (bench_reference(a.reference_steps, _sbx_python(a.sbx_python), algos)
            if "reference" in parts else {})
    log("reference", refs)
    runs = {}
    for key in a.configs.split(",") if "train" in parts and a.together else ():
        name, (sub, threads, envs) = CONFIGS[key]
        together = train_together(algos, {"task": a.task, "steps": a.train_steps,
                                          "policy_period": a.policy_period,
                                          "in_subprocess": sub, "threads": threads,
                                          "envs": envs})
        for algo, r in together.items():
            runs[f"{algo}: {name}"] = r
            log(f"{algo}: {name}", r)
    for algo in algos if "train" in parts and not a.together else ():
        for key in a.configs.split(","):
            name, (sub, threads, envs) = CONFIGS[key]
            name = f"{algo}: {name}"
            runs[name] = bench_train(a.task, a.train_steps, a.policy_period, sub, threads, envs,
                                     algo)
            log(name, runs[name])
    out = {"env": env, "learner": learners, "reference": refs, "train": runs,
           "matmul_gflops": gflops, "target_s": TARGET_S}
    sac_runs = [r for r in runs.values() if r["algo"] == "sac"]
    if sac_runs:
        out["projected_40k_s"] = PAPER_STEPS / max(r["steps_per_s"] for r in sac_runs)
    for lr in learners:
        lr["floor_40k_s"] = PAPER_STEPS * lr["gflop_per_update"] / gflops
        lr["matmul_share"] = lr["updates_per_s"] * lr["gflop_per_update"] / gflops
    if a.json:
        print(json.dumps(out, indent=1))
    else:
        report(a, out)
    return 0 if out.get("projected_40k_s", 0.0) <= TARGET_S else 1


CONFIGS = {"overlap1": ("overlapped, env in a subprocess, 1 thread (default)", (True, None, 1)),
           "overlap2": ("overlapped, env in a subprocess, 2 threads", (True, 2, 1)),
           "envs2": ("overlapped, 2 envs in subprocesses, 2 updates per vector step",
                     (True, None, 2)),
           "inproc1": ("in process, no overlap, 1 thread", (False, 1, 1)),
           "inproc2": ("in process, no overlap, 2 threads", (False, 2, 1))}
"""The training configurations (``--configs``): name, (subprocess, threads, envs)."""


def report(a, out: dict) -> None:
    env, learners, refs, runs = out["env"], out["learner"], out["reference"], out["train"]
    gflops = out["matmul_gflops"]
    if env is not None:
        print(f"environment alone ({a.task}, policy period {a.policy_period} ms, random "
              f"actions): {env['steps_per_s']:.0f} steps/s, reset {env['reset_s'] * 1e3:.0f} ms "
              f"per episode ({env['episodes']} episodes)")
    for lr in learners:
        print(f"learner alone, {lr['algo']}, {lr['threads']} torch thread(s): "
              f"{lr['updates_per_s']:.1f} updates/s  (40k: "
              f"{PAPER_STEPS / lr['updates_per_s'] / 60:.1f} min; {lr['gflop_per_update']:.2f} "
              f"GFLOP per update, {lr['matmul_share']:.0%} of this core's matmul rate)")
    for name, rate in refs.items():
        print(f"reference, {name}: " + ("not measured" if rate is None else
              f"{rate:.1f} steps/s on a trivial environment (40k: "
              f"{PAPER_STEPS / rate / 60:.1f} min)"))
    for name, r in runs.items():
        print(f"training ({name}): {r['steps_per_s']:.1f} steps/s  "
              f"(40k: {PAPER_STEPS / r['steps_per_s'] / 60:.1f} min; this run "
              f"{r['wall_s']:.0f} s wall, {r['episodes']} episodes)")
    sb3 = refs.get("SB3, 1 torch thread")
    cq = refs.get("CrossQ (sb3-contrib), 1 torch thread")
    if sb3 and cq:
        print(f"ratio: CrossQ's own learn runs at {cq / sb3:.2f} x SB3's SAC on the trivial "
              "environment")
    for algo in ("sac", "crossq"):
        default = runs.get(f"{algo}: {CONFIGS['overlap1'][0]}")
        if sb3 and default:
            print(f"ratio: {algo}'s default training runs at {default['steps_per_s'] / sb3:.2f} "
                  "x SB3's own SAC on the trivial environment (1.00 = the environment and the "
                  "overlap cost nothing)")
    sac_d = runs.get(f"sac: {CONFIGS['overlap1'][0]}")
    cq_d = runs.get(f"crossq: {CONFIGS['overlap1'][0]}")
    if sac_d and cq_d:
        print(f"ratio: crossq / sac default training on {a.task}: "
              f"{cq_d['steps_per_s'] / sac_d['steps_per_s']:.2f}")
    for lr in learners:
        if lr["threads"] == 1:
            print(f"arithmetic, {lr['algo']}: {lr['gflop_per_update']:.2f} GFLOP per gradient "
                  f"step; this core multiplies at {gflops:.1f} GFLOP/s, so 40k steps need at "
                  f"least {lr['floor_40k_s'] / 60:.1f} min of one core's matrix products")
    for algo in ("sac", "crossq"):
        mine = [lr["updates_per_s"] for lr in learners if lr["algo"] == algo]
        trained = [r["steps_per_s"] for r in runs.values() if r["algo"] == algo]
        if mine and env is not None:
            print(f"bound, {algo}: the learner ({max(mine):.1f} updates/s at best) vs the "
                  f"environment ({env['steps_per_s']:.0f} steps/s)"
                  + (f"; projected 40k steps: {PAPER_STEPS / max(trained) / 60:.1f} min "
                     f"(target {TARGET_S / 60:.0f} min)" if trained else ""))


if __name__ == "__main__":
    sys.exit(main())
