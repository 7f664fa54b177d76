"""The Gymnasium environment: checkers, action mapping, rate limit, trials as run_trial's."""

from __future__ import annotations

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import contact_skills  # registers the environments
from contact_skills.control.gains import PAPER_LIMITS
from contact_skills.rl.env import (
    ContactSkillEnv,
    action_to_stiffness,
    default_dmp,
    observation_bounds,
    observe,
    requested_stiffness,
    stiffness_to_action,
)
from contact_skills.runtime import TASKS, FixedStiffness, run_trial
from contact_skills.tasks import peg_in_hole as P


@pytest.fixture(scope="session")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.getbasetemp() / "dmp-cache"


@pytest.fixture(scope="session")
def peg_dmp(cache_dir):
    return default_dmp("peg-in-hole", cache_dir=cache_dir)


def test_make_out_of_the_box_caches_the_dmp(monkeypatch, cache_dir, peg_dmp):
    monkeypatch.setenv("CONTACT_SKILLS_CACHE", str(cache_dir))
    env = gym.make("contact_skills/PegInHole-v0")
    assert env.unwrapped.dmp.n_basis == 100
    np.testing.assert_array_equal(env.unwrapped.dmp.w_wrench, peg_dmp.w_wrench)
    obs, info = env.reset(seed=3)
    assert obs.shape == (13,) and obs.dtype == np.float32 and info == {
        "trial": 0, "seed": 3, "offset": [0.0, 0.0, 0.0]}


def test_missing_task_is_a_clear_error(monkeypatch):
    monkeypatch.delitem(TASKS, "adhesive-strip", raising=False)
    with pytest.raises(ValueError, match="unknown task 'adhesive-strip'; known: peg-in-hole"):
        gym.make("contact_skills/AdhesiveStrip-v0", dmp=object())


def test_import_contact_skills_registers_the_ids_and_stays_light():
    """A fresh ``import contact_skills`` registers every id (the spec resolves without importing
    the RL package) and loads neither torch nor MuJoCo."""
    code = (
        "import sys, contact_skills\n"
        "heavy = sorted(m for m in ('torch', 'mujoco') if m in sys.modules)\n"
        "import gymnasium\n"
        "for env_id, task in contact_skills.ENV_IDS.items():\n"
        "    spec = gymnasium.spec(env_id)\n"
        "    assert spec.entry_point == 'contact_skills.rl.env:ContactSkillEnv', spec\n"
        "    assert spec.kwargs == {'task': task}, spec.kwargs\n"
        "assert 'contact_skills.rl' not in sys.modules\n"
        "print(heavy)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
    assert contact_skills.ENV_IDS == {"contact_skills/PegInHole-v0": "peg-in-hole",
                                      "contact_skills/AdhesiveStrip-v0": "adhesive-strip"}


def test_make_resolves_in_a_fresh_process(cache_dir, peg_dmp):
    """``gymnasium.make`` of a registered id works right after ``import contact_skills``."""
    code = (
        "import sys, contact_skills, gymnasium\n"
        "assert 'torch' not in sys.modules and 'mujoco' not in sys.modules\n"
        f"env = gymnasium.make('contact_skills/PegInHole-v0', cache_dir={str(cache_dir)!r})\n"
        "obs, info = env.reset(seed=2)\n"
        "print(type(env.unwrapped).__name__, env.unwrapped.task.name, obs.shape, info)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split("\n")[-2] == (
        "ContactSkillEnv peg-in-hole (13,) {'trial': 0, 'seed': 2, 'offset': [0.0, 0.0, 0.0]}")


def test_env_checkers_pass_without_warnings(peg_dmp):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    for extra in ((), ("phase", "errors")):
        env = ContactSkillEnv("peg-in-hole", peg_dmp, extra_observations=extra)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            check_env(env, skip_render_check=True)
            sb3_check_env(env, warn=True)
        assert env.observation_space.shape == (13 + 11 * bool(extra),)


def test_action_mapping_at_the_bounds():
    np.testing.assert_array_equal(action_to_stiffness(-np.ones(6)), [20, 20, 20, 1, 1, 1])
    np.testing.assert_array_equal(action_to_stiffness(np.ones(6)), [2000] * 3 + [40] * 3)
    np.testing.assert_array_equal(action_to_stiffness(np.full(6, 7.0)), [2000] * 3 + [40] * 3)
    K = np.array([600, 50, 1500, 13, 0.5 + 1, 39])
    np.testing.assert_allclose(action_to_stiffness(stiffness_to_action(K)), K, rtol=1e-14)


def test_reset_seed_and_trials(peg_dmp):
    env = ContactSkillEnv("peg-in-hole", peg_dmp, seed=5, first_trial=2, trial_stride=3)
    assert env.reset()[1]["trial"] == 2
    assert env.reset()[1]["trial"] == 5
    o1, i1 = env.reset(seed=9)
    o2, i2 = env.reset(seed=9)
    assert i1 == i2 == {"trial": 2, "seed": 9, "offset": [0.0, 0.0, 0.0]}
    np.testing.assert_array_equal(o1, o2)
    assert env.reset(options={"trial": 40})[1]["trial"] == 40


def test_episode_equals_run_trial_at_fixed_stiffness(peg_dmp):
    """An episode that requests the task's stiffness throughout is run_trial's trial (seed, i):
    same sample, start, reference and execution; the last reward carries kappa = 100."""
    env = ContactSkillEnv("peg-in-hole", peg_dmp, policy_period=100, seed=4)
    env.reset(options={"trial": 1})
    a = stiffness_to_action(P.STIFFNESS)
    rewards, done = [], False
    while not done:
        _, r, done, truncated, info = env.step(a)
        rewards.append(r)
        assert not truncated
    ref = run_trial(P.PegInHole(), peg_dmp, FixedStiffness(P.STIFFNESS), seed=4, trial=1)
    rec = env.trial.execution.record()
    assert info["outcome"] == ref.outcome and info["is_success"] == ref.success
    assert info["depth"] == ref.info["depth"] and info["trial"] == 1
    assert len(rec) == len(ref.record)
    np.testing.assert_allclose(rec.p, ref.record.p, atol=1e-9)
    np.testing.assert_allclose(rec.K, ref.record.K, rtol=1e-12)
    assert 0 < rewards[0] <= 2.0
    if ref.outcome == "finished":
        assert rewards[-1] > 100.0


class _JudgedFailed(ContactSkillEnv):
    """The same trials, each judged a failure by the task: a finished episode that missed the
    task's criterion (as a strip episode with a segment unseated does), without searching for
    one."""

    def _judge(self):
        return {**super()._judge(), "is_success": False}


def test_task_completion_pays_kappa_only_for_a_success(peg_dmp):
    """``completion="task"``: a finished episode the task judges failed scores ``kappa = -50``
    (eq. 31's terminated), not 100: its last reward is 150 below the paper's, every other the
    same; under the paper's completion the judgement does not enter the reward."""
    def episode(env):
        env.reset(options={"trial": 1})
        a, rewards, done = stiffness_to_action(P.STIFFNESS), [], False
        while not done:
            _, r, done, _, info = env.step(a)
            rewards.append(r)
        return np.array(rewards), info

    paper, info = episode(_JudgedFailed("peg-in-hole", peg_dmp, seed=4))
    task, info_task = episode(_JudgedFailed("peg-in-hole", peg_dmp, seed=4, completion="task"))
    assert info["outcome"] == info_task["outcome"] == "finished" and not info_task["is_success"]
    np.testing.assert_array_equal(task[:-1], paper[:-1])
    assert paper[-1] - task[-1] == pytest.approx(150.0)


@settings(max_examples=4, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(actions=st.lists(st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6),
                        min_size=3, max_size=12),
       mode=st.sampled_from(["cycle", "policy"]))
def test_rate_limit_holds_for_any_actions(peg_dmp, actions, mode):
    env = ContactSkillEnv("peg-in-hole", peg_dmp, policy_period=10, rate_limit=mode)
    env.reset(seed=0)
    for a in actions:
        if env.step(np.asarray(a, np.float32))[2]:
            break
    K = env.trial.execution.record().K
    assert np.all(np.abs(np.diff(K, axis=0)) <= PAPER_LIMITS.max_step + 1e-9)
    if mode == "policy":  # the paper's bound per policy step
        assert np.all(np.abs(K[10::10] - K[:-10:10]) <= PAPER_LIMITS.max_step + 1e-9)
    assert np.all(K >= PAPER_LIMITS.lower) and np.all(K <= PAPER_LIMITS.upper)


def test_offset_range_shifts_each_episode_by_its_own_draw(peg_dmp):
    """With ``offset_range`` every episode's reference is shifted along +y by a draw from the
    range, the same for the same (seed, trial) and different across trials; the trial's own
    variation (its sample) is the one without the option."""
    plain = ContactSkillEnv("peg-in-hole", peg_dmp, seed=3)
    ranged = ContactSkillEnv("peg-in-hole", peg_dmp, seed=3, offset_range=(0.0, 0.003))
    shifts = []
    for trial in range(4):
        _, info = ranged.reset(options={"trial": trial})
        plain.reset(options={"trial": trial})
        dy = info["offset"][1]
        assert 0.0 <= dy <= 0.003 and info["offset"][0] == info["offset"][2] == 0.0
        assert ranged.trial.sample == plain.trial.sample
        np.testing.assert_allclose(ranged.trial.execution.reference.positions[0] -
                                   plain.trial.execution.reference.positions[0], [0, dy, 0],
                                   atol=1e-9)
        assert ranged.reset(options={"trial": trial})[1]["offset"][1] == dy
        shifts.append(dy)
    assert len(set(shifts)) == 4
    with pytest.raises(ValueError, match="offset_range"):
        ContactSkillEnv("peg-in-hole", peg_dmp, offset_range=(0.003, 0.0))


def test_reward_scale_follows_the_task_s_termination_rule(peg_dmp):
    from contact_skills.rl.reward import PAPER_REWARD, scaled_to_termination
    from contact_skills.runtime.task import get_task

    for name in ("peg-in-hole", "adhesive-strip"):
        rule = get_task(name).termination
        env = ContactSkillEnv(name, peg_dmp, reward_scale="termination")
        assert env.reward_params == scaled_to_termination(rule)
        assert ContactSkillEnv(name, peg_dmp).reward_params == PAPER_REWARD
    assert ContactSkillEnv("adhesive-strip", peg_dmp, reward_scale="termination"
                           ).reward_params.e_F == get_task("adhesive-strip").termination.force


def test_bad_options_rejected(peg_dmp):
    with pytest.raises(ValueError, match="rate_limit"):
        ContactSkillEnv("peg-in-hole", peg_dmp, rate_limit="step")
    with pytest.raises(ValueError, match="unknown extra observations"):
        ContactSkillEnv("peg-in-hole", peg_dmp, extra_observations=("velocity",))
    with pytest.raises(ValueError, match="policy_period"):
        ContactSkillEnv("peg-in-hole", peg_dmp, policy_period=0)
    with pytest.raises(ValueError, match="reward_scale must be one of paper, termination"):
        ContactSkillEnv("peg-in-hole", peg_dmp, reward_scale="sensor")
    with pytest.raises(ValueError, match="completion must be one of paper, task"):
        ContactSkillEnv("peg-in-hole", peg_dmp, completion="judge")
    with pytest.raises(RuntimeError, match="reset"):
        ContactSkillEnv("peg-in-hole", peg_dmp).step(np.zeros(6, np.float32))


def test_observation_helpers_are_the_env_s(peg_dmp):
    """``observe``, ``observation_bounds`` and ``requested_stiffness`` (shared with the policy
    stiffness source) give what the environment sees and requests."""
    low, high = observation_bounds(("phase",))
    assert low.shape == high.shape == (14,) and low[13] == 0.0 and high[13] == 1.0
    with pytest.raises(ValueError, match="unknown extra observations"):
        observation_bounds(("speed",))
    env = ContactSkillEnv("peg-in-hole", peg_dmp, extra_observations=("phase", "errors"),
                          rate_limit="policy")
    obs0, _ = env.reset(seed=0)
    ex = env.trial.execution
    obs, (p, _, _), k = observe(ex, env.extra_observations, env.observation_space.low,
                                env.observation_space.high)
    np.testing.assert_array_equal(obs, obs0)
    assert k == 0 and obs[13] == 0.0
    np.testing.assert_array_equal(obs[:3], p.astype(np.float32))
    K = requested_stiffness(np.ones(6), ex, "policy")  # one rate-limit step toward the top
    np.testing.assert_array_equal(K, np.minimum(ex.K + PAPER_LIMITS.max_step, PAPER_LIMITS.upper))
    np.testing.assert_array_equal(requested_stiffness(np.ones(6), ex, "cycle"), PAPER_LIMITS.upper)
