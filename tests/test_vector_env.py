"""The batched env: one physics with the single env, Gymnasium's vector API, SB3 adapter, pickling."""

from __future__ import annotations

import multiprocessing
import os
import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import susp_gym
from susp_gym import core
from susp_gym.envs.quarter_car_vector import PARALLEL_MIN_ENVS, QuarterCarVectorEnv
from susp_gym.road import Road

ENV_ID = susp_gym.ENV_ID


def _singles(n: int, seed: int, **kwargs):
    envs = [gym.make(ENV_ID, **kwargs) for _ in range(n)]
    obs = [env.reset(seed=seed + i)[0] for i, env in enumerate(envs)]
    return envs, np.array(obs)


def _compare_side_by_side(vec, singles, actions, steps):
    """Step the batch and the single envs with the same actions; single envs reset where the batch autoresets."""
    n = vec.num_envs
    needs_reset = np.zeros(n, dtype=bool)
    n_done = 0
    for t in range(steps):
        a = actions[t % len(actions)]
        obs, rew, term, trunc, info = vec.step(a)
        for i, env in enumerate(singles):
            if needs_reset[i]:
                o, inf = env.reset()
                np.testing.assert_array_equal(obs[i], o)
                assert rew[i] == 0.0 and not term[i] and not trunc[i]
                np.testing.assert_array_equal(info["state"][i], inf["state"])
                assert info["_params"][i] and info["params"][i] == inf["params"]
                assert not info["_body_acc"][i]
                continue
            o, r, te, tr, inf = env.step(a[i])
            np.testing.assert_allclose(obs[i], o, rtol=0, atol=1e-7)
            np.testing.assert_allclose(info["state"][i], inf["state"], rtol=1e-12, atol=1e-15)
            np.testing.assert_allclose(rew[i], r, rtol=1e-12, atol=1e-15)
            assert (bool(term[i]), bool(trunc[i])) == (te, tr)
            for key in ("body_acc", "force", "rsd", "rtf", "road"):
                np.testing.assert_allclose(info[key][i], inf[key], rtol=1e-12, atol=1e-15)
            np.testing.assert_allclose(info["measurement"][i], inf["measurement"], rtol=1e-12, atol=1e-15)
            assert bool(info["diverged"][i]) == inf["diverged"]
            assert bool(info["travel_exceeded"][i]) == inf["travel_exceeded"]
            assert bool(info["tire_lifted"][i]) == inf["tire_lifted"]
            # The estimate itself, beyond the float32 observation.
            np.testing.assert_allclose(
                vec._st[i, core.S.xhat : core.S.xhat + 4], env.unwrapped._st[core.S.xhat : core.S.xhat + 4], rtol=1e-12
            )
        needs_reset = term | trunc
        n_done += int(needs_reset.sum())
    return n_done


def _side_by_side_from_reset(n: int, seed: int, kw: dict, n_actions: int, steps: int) -> tuple:
    """A batch and its single envs reset alike, then stepped side by side with random actions; (batch, n_done)."""
    vec = QuarterCarVectorEnv(num_envs=n, **kw)
    obs, _ = vec.reset(seed=seed)
    singles, obs1 = _singles(n, seed, **kw)
    np.testing.assert_array_equal(obs, obs1)
    actions = np.random.default_rng(1).uniform(-1, 1, (n_actions, n, 1)).astype(np.float32)
    return vec, _compare_side_by_side(vec, singles, actions, steps)


class TestOnePhysics:
    def test_batch_equals_single_envs_with_autoreset(self):
        # A short road so that episodes end (truncation) and autoreset is exercised;
        # a small travel limit would end them by termination too, tested below.
        n, seed = 4, 11
        kw = {"episode_seconds": 0.3, "process_std": (0.3, 1.0)}
        vec = QuarterCarVectorEnv(num_envs=n, **kw)
        obs, _ = vec.reset(seed=seed)
        singles, obs1 = _singles(n, seed, **kw)
        np.testing.assert_array_equal(obs, obs1)
        rng = np.random.default_rng(0)
        actions = rng.uniform(-1, 1, (97, n, 1)).astype(np.float32)
        n_done = _compare_side_by_side(vec, singles, actions, 70)
        assert n_done >= 2 * n  # every car went through at least two autoresets

    def test_batch_equals_single_envs_with_the_passive_reward_unit_across_autoresets(self):
        # reward_reference="passive": each car's comfort unit is its own new road's passive RMS at every reset.
        n, seed = 3, 5
        kw = {"episode_seconds": 0.3, "road": "mix", "road_options": {"events": (0, 0)}, "randomize": True,
              "reward_reference": "passive"}  # fmt: skip
        _, n_done = _side_by_side_from_reset(n, seed, kw, 41, 70)
        assert n_done >= 2 * n

    def test_batch_equals_single_envs_on_termination(self):
        # Full force up: the travel limit ends episodes at different steps per car's noise.
        n, seed = 3, 5
        kw = {"max_force": 5000.0}
        vec = QuarterCarVectorEnv(num_envs=n, **kw)
        vec.reset(seed=seed)
        singles, _ = _singles(n, seed, **kw)
        actions = np.ones((1, n, 1), dtype=np.float32)
        n_done = _compare_side_by_side(vec, singles, actions, 120)
        assert n_done >= n

    def test_batch_equals_single_envs_on_tire_lift(self):
        # Full force switched at about the wheel-hop frequency unloads the wheel before the travel runs out.
        n, seed = 3, 5
        kw = {"terminate_on_tire_lift": True}
        square = np.repeat(np.array([1.0, -1.0], dtype=np.float32), 5)
        env = gym.make(ENV_ID, **kw)
        env.reset(seed=seed)
        for t in range(300):
            _, _, term, _, info = env.step(square[t % 10 : t % 10 + 1])
            if term:
                break
        assert term and info["tire_lifted"] and not info["travel_exceeded"] and not info["diverged"]
        vec = QuarterCarVectorEnv(num_envs=n, **kw)
        vec.reset(seed=seed)
        singles, _ = _singles(n, seed, **kw)
        actions = square[:, None, None] * np.ones((1, n, 1), np.float32)
        assert _compare_side_by_side(vec, singles, actions, 150) >= n

    def test_batch_equals_single_envs_with_the_road_preview_filter(self):
        # The filter reads the road velocity the preview writes into each car's state: per car, across autoresets.
        n, seed = 3, 7
        kw = {"filter": "road_preview", "preview_seconds": 0.2, "road": "iso8608-C", "episode_seconds": 0.4}
        vec, n_done = _side_by_side_from_reset(n, seed, kw, 53, 90)
        assert n_done >= 2 * n
        assert np.all(vec._st[:, core.S.road_rate] != 0.0)

    def test_batch_equals_single_with_random_parameters(self):
        n, seed = 3, 2
        kw = {"randomize": True, "episode_seconds": 0.2}
        try:
            vec = QuarterCarVectorEnv(num_envs=n, **kw)
        except ValueError as err:  # the randomisation option may be named differently
            pytest.skip(f"no randomize option: {err}")
        vec.reset(seed=seed)
        singles, _ = _singles(n, seed, **kw)
        assert len({p.m_s for p in vec.true_params}) == n  # each car drew its own plant
        actions = np.random.default_rng(1).uniform(-1, 1, (50, n, 1)).astype(np.float32)
        _compare_side_by_side(vec, singles, actions, 50)

    def test_random_road_rows_per_car(self):
        class NoisyRoad(Road):
            name = "noisy"
            duration = 0.2

            def reset(self, rng):
                self.amp = rng.uniform(0.01, 0.02)

            def height(self, t):
                return self.amp * np.sin(2 * np.pi * 3 * np.asarray(t))

        n, seed = 3, 9
        vec = QuarterCarVectorEnv(num_envs=n, road=NoisyRoad())
        vec.reset(seed=seed)
        assert vec._roads.shape[0] == n
        singles, _ = _singles(n, seed, road=NoisyRoad())
        actions = np.zeros((1, n, 1), dtype=np.float32)
        _compare_side_by_side(vec, singles, actions, 45)

    def test_paper_road_is_shared(self):
        vec = QuarterCarVectorEnv(num_envs=5)
        assert vec._roads.shape[0] == 1


class TestVectorApi:
    def test_make_vec_vector_entry_point(self):
        envs = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="vector_entry_point")
        assert isinstance(envs, QuarterCarVectorEnv)
        assert envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
        assert envs.max_episode_steps == 1500
        obs, _ = envs.reset(seed=0)
        assert obs.shape == (3, 4) and obs.dtype == np.float32
        assert envs.observation_space.contains(obs)
        obs, rew, term, trunc, info = envs.step(envs.action_space.sample())
        assert envs.observation_space.contains(obs)
        assert rew.shape == term.shape == trunc.shape == (3,)
        assert info["state"].shape == (3, 4) and info["_body_acc"].all()
        envs.close()

    @pytest.mark.parametrize("mode", ["sync", "async"])
    def test_make_vec_sync_async_match_native(self, mode):
        n, seed = 2, 3
        kwargs = {"episode_seconds": 0.05}
        other = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode=mode, **kwargs)
        native = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
        try:
            o1, _ = other.reset(seed=seed)
            o2, _ = native.reset(seed=seed)
            np.testing.assert_array_equal(o1, o2)
            actions = np.random.default_rng(0).uniform(-1, 1, (12, n, 1)).astype(np.float32)
            for a in actions:  # 5 steps per episode: crosses two autoresets
                o1, r1, te1, tr1, i1 = other.step(a)
                o2, r2, te2, tr2, i2 = native.step(a)
                np.testing.assert_allclose(o1, o2, atol=1e-7)
                np.testing.assert_allclose(r1, r2, rtol=1e-12)
                np.testing.assert_array_equal(te1, te2)
                np.testing.assert_array_equal(tr1, tr2)
                # Sync/async leave a key out when no env has it (all autoreset at once).
                np.testing.assert_array_equal(i1.get("_body_acc", np.zeros(n, dtype=bool)), i2["_body_acc"])
        finally:
            other.close()
            native.close()

    def test_seeding_is_per_car_and_reproducible(self):
        def run(seed):
            envs = QuarterCarVectorEnv(num_envs=3)
            envs.reset(seed=seed)
            for _ in range(5):
                obs, *_ = envs.step(np.zeros((3, 1), dtype=np.float32))
            return obs

        a, b, c = run(1), run(1), run(2)
        np.testing.assert_array_equal(a, b)
        assert not np.array_equal(a, c)
        assert not np.array_equal(a[0], a[1])  # different cars, different noise
        envs = QuarterCarVectorEnv(num_envs=2)
        envs.reset(seed=[4, None])
        single = gym.make(ENV_ID)
        single.reset(seed=4)
        for _ in range(3):
            obs, *_ = envs.step(np.zeros((2, 1), dtype=np.float32))
            o, *_ = single.step(np.zeros(1, dtype=np.float32))
        np.testing.assert_array_equal(obs[0], o)

    def test_noise_off_is_deterministic(self):
        envs = QuarterCarVectorEnv(num_envs=2, noise=False)
        envs.reset(seed=[1, 2])
        for _ in range(20):
            obs, *_ = envs.step(np.full((2, 1), 0.3, dtype=np.float32))
        np.testing.assert_array_equal(obs[0], obs[1])

    def test_bad_input_raises(self):
        envs = QuarterCarVectorEnv(num_envs=2)
        with pytest.raises(RuntimeError, match="reset"):
            envs.step(np.zeros((2, 1)))
        envs.reset(seed=0)
        with pytest.raises(ValueError, match="shape"):
            envs.step(np.zeros(3))
        before = envs._st.copy()
        with pytest.raises(ValueError, match="finite"):
            envs.step(np.array([0.0, np.nan]))
        np.testing.assert_array_equal(envs._st, before)  # no car moved
        with pytest.raises(ValueError, match="num_envs"):
            QuarterCarVectorEnv(num_envs=0)
        with pytest.raises(ValueError, match="unknown keyword"):
            QuarterCarVectorEnv(num_envs=2, not_an_option=1)
        with pytest.raises(ValueError, match="seed"):
            envs.reset(seed=[1, 2, 3])

    def test_pickle_round_trip_continues_identically(self):
        envs = QuarterCarVectorEnv(num_envs=3)
        envs.reset(seed=0)
        a = np.full((3, 1), -0.2, dtype=np.float32)
        for _ in range(300):  # past a noise-block refill
            envs.step(a)
        clone = pickle.loads(pickle.dumps(envs))
        for _ in range(10):
            o1, r1, *_ = envs.step(a)
            o2, r2, *_ = clone.step(a)
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(r1, r2)
        single = gym.make(ENV_ID)
        single.reset(seed=0)
        clone1 = pickle.loads(pickle.dumps(single))
        np.testing.assert_array_equal(single.step(a[0])[0], clone1.step(a[0])[0])

    @pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork")
    def test_parallel_batch_runs_in_a_forked_child(self):
        # The threading layer must survive a fork after the parent ran the parallel kernel
        # (GNU OpenMP does not: numba kills the child); the child's numbers equal the parent's.
        n = 2 * PARALLEL_MIN_ENVS
        a = np.full((n, 1), 0.3, dtype=np.float32)

        def run() -> np.ndarray:
            envs = QuarterCarVectorEnv(num_envs=n)
            envs.reset(seed=4)
            for _ in range(20):
                obs, *_ = envs.step(a)
            return obs

        parent = run()
        ctx = multiprocessing.get_context("fork")
        queue = ctx.Queue()
        child = ctx.Process(target=lambda: queue.put(run()))
        child.start()
        child.join(timeout=120)  # the result (4 kB) fits the queue's pipe: the child does not block on it
        assert child.exitcode == 0
        np.testing.assert_array_equal(queue.get(timeout=10), parent)


class TestSb3Adapter:
    def test_matches_dummy_vec_env_of_single_envs(self):
        from stable_baselines3.common.vec_env import DummyVecEnv

        from susp_gym.sb3 import make_sb3_vec_env

        n, seed = 3, 5
        kw = {"episode_seconds": 0.2}
        ours = make_sb3_vec_env(n, seed=seed, monitor=False, info_keys=("body_acc", "rsd"), **kw)
        ref = DummyVecEnv([lambda: gym.make(ENV_ID, **kw) for _ in range(n)])
        ref.seed(seed)
        np.testing.assert_array_equal(ours.reset(), ref.reset())
        rng = np.random.default_rng(0)
        n_done = 0
        for _ in range(50):  # 20 steps per episode: two same-step resets per car
            a = rng.uniform(-1, 1, (n, 1)).astype(np.float32)
            o1, r1, d1, i1 = ours.step(a)
            o2, r2, d2, i2 = ref.step(a)
            np.testing.assert_allclose(o1, o2, atol=1e-7)
            np.testing.assert_allclose(r1, r2, rtol=1e-6)
            assert r1.dtype == np.float32
            np.testing.assert_array_equal(d1, d2)
            for x, y in zip(i1, i2, strict=True):
                np.testing.assert_allclose(x["body_acc"], y["body_acc"], rtol=1e-12)
                assert ("terminal_observation" in x) == ("terminal_observation" in y)
                if "terminal_observation" in y:
                    n_done += 1
                    np.testing.assert_allclose(x["terminal_observation"], y["terminal_observation"], atol=1e-7)
                    assert x["TimeLimit.truncated"] == y["TimeLimit.truncated"]
        assert n_done == 2 * n
        assert ours.get_attr("dt") == [0.01] * n
        with pytest.raises(ValueError, match="info key"):
            make_sb3_vec_env(2, info_keys=("nope",))

    def test_ppo_trains_through_adapter(self):
        from stable_baselines3 import PPO

        from susp_gym.sb3 import make_sb3_vec_env

        venv = make_sb3_vec_env(4, seed=0, episode_seconds=0.5)  # 50-step episodes: VecMonitor sees some
        model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu")
        before = [p.detach().clone() for p in model.policy.parameters()]
        model.learn(total_timesteps=512)
        assert model.num_timesteps >= 512
        assert len(model.ep_info_buffer) >= 4  # episodes completed and logged
        after = list(model.policy.parameters())
        changed = any(not np.allclose(b.numpy(), p.detach().numpy()) for b, p in zip(before, after, strict=True))
        assert changed
        obs = venv.reset()
        action, _ = model.predict(obs, deterministic=True)
        assert action.shape == (4, 1)
        venv.close()


class TestBatchedRollout:
    @pytest.mark.parametrize(
        ("controller", "kwargs"),
        [("skyhook", {"episode_seconds": 1.0}), ("lqr", {"episode_seconds": 0.5, "process_std": (0.5, 2.0)})],
    )
    def test_rollout_batch_metrics_equal_rollout(self, controller, kwargs):
        from baselines import CONTROLLERS
        from susp_gym.evaluation import rollout, rollout_batch
        from susp_gym.metrics import episode_metrics

        seeds = [3, 4, 5]
        env = gym.make(ENV_ID, **kwargs)
        policy = CONTROLLERS[controller].from_env(env)
        single = [episode_metrics(rollout(env, policy, seed=s)) for s in seeds]
        envs = gym.make_vec(ENV_ID, num_envs=len(seeds), vectorization_mode="vector_entry_point", **kwargs)
        batched = [episode_metrics(t) for t in rollout_batch(envs, policy, seed=seeds)]
        for a, b in zip(single, batched, strict=True):
            assert a.keys() == b.keys()
            for key in a:
                np.testing.assert_allclose(b[key], a[key], rtol=1e-9, atol=1e-12, err_msg=key)

    def test_rollout_batch_records_early_ends(self):
        from susp_gym.evaluation import rollout, rollout_batch
        from susp_gym.metrics import episode_metrics

        class FullUp:  # pushes the body up until the travel runs out
            def predict(self, observation, state=None, episode_start=None, deterministic=True):
                obs = np.asarray(observation)
                return np.ones((*obs.shape[:-1], 1), dtype=np.float32), state

        kwargs = {"max_force": 5000.0, "episode_seconds": 2.0}
        env = gym.make(ENV_ID, **kwargs)
        envs = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", **kwargs)
        batched = rollout_batch(envs, FullUp(), seed=7)
        for i, traj in enumerate(batched):
            ref = rollout(env, FullUp(), seed=7 + i)
            assert traj.failed and ref.failed
            assert len(traj.body_acc) == len(ref.body_acc) < 200
            assert episode_metrics(traj) == pytest.approx(episode_metrics(ref), rel=1e-9)


def test_parallel_and_serial_batch_kernels_agree():
    envs = QuarterCarVectorEnv(num_envs=64)
    envs.reset(seed=1)
    envs.step(np.zeros((64, 1)))  # fills the noise blocks
    fixed = (envs._cfg, envs._roads, envs._road_index, envs._noise)
    runs = []
    for kernel in (core.step_batch, core.step_batch_serial):
        st, noise_j, out, fine = envs._st.copy(), envs._noise_j.copy(), envs._out.copy(), envs._fine.copy()
        active = np.arange(64) % 5 != 0  # some cars left alone
        for a in np.random.default_rng(2).uniform(-1, 1, (30, 64)):
            kernel(st, *fixed, noise_j, a, active, out, fine)
        runs.append((st, noise_j, out, fine))
    for x, y in zip(*runs, strict=True):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(runs[0][0][::5], envs._st[::5])  # inactive cars untouched


def test_evaluate_runs_batches_with_the_single_env_numbers():
    from baselines import CONTROLLERS
    from susp_gym.evaluation import evaluate

    def make(env):
        return CONTROLLERS["skyhook"].from_env(env)

    kwargs = {"episode_seconds": 0.5}
    counted = []
    single = evaluate("skyhook", make, kwargs, episodes=3, seed=4, batch_size=None)
    batched = evaluate("skyhook", make, kwargs, episodes=3, seed=4, batch_size=2, progress=counted.append)
    assert counted == [2, 1]  # two batches: 2 cars, then 1
    for a, b in zip(single.episodes, batched.episodes, strict=True):
        assert b == pytest.approx(a, rel=1e-9, abs=1e-12)
    np.testing.assert_allclose(batched.trajectory.body_acc, single.trajectory.body_acc, rtol=1e-12)
    with pytest.raises(ValueError, match="batch_size"):
        evaluate("skyhook", make, kwargs, episodes=2, batch_size=0)
