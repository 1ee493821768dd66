"""agents/: the observation map, the Agent policy wrapper, loading, and the shipped agents."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from agents import FEATURE_SCALE, features, load_agent, shipped_agents
from agents.agent import TRAINED_DIR, Agent
from agents.algos import ALGOS, default_hyperparams, split_hyperparams
from agents.features import MemorySpec, feature_space
from agents.vec_env import FeatureVecEnv
from susp_gym.params import PAPER_PARAMS

SHIPPED_RECORD_KEYS = ("algo", "command", "seed", "total_timesteps", "timesteps_done", "wall_time_s", "steps_per_s")


def test_features_are_body_motion_rsd_and_relative_velocity() -> None:
    obs = np.array([0.05, -0.1, 0.02, 0.4], dtype=np.float32)
    f = features(obs)
    assert f.dtype == np.float32 and f.shape == (4,)
    np.testing.assert_allclose(f, [0.05 / 0.1, -0.1 / 0.2, 0.03 / 0.15, -0.5 / 0.5], rtol=1e-6)
    assert FEATURE_SCALE[2] == PAPER_PARAMS.x_r  # f[2] is the RSD of eq. 23 on the paper's car
    batch = np.stack([obs, 2 * obs])
    np.testing.assert_allclose(features(batch)[1], 2 * f, rtol=1e-6)
    with pytest.raises(ValueError, match=r"shape \(4,\)"):
        features(np.zeros(3))


def test_relative_features_leave_out_the_absolute_positions() -> None:
    obs = np.array([0.05, -0.1, 0.02, 0.4], dtype=np.float32)
    np.testing.assert_allclose(features(obs, "relative"), features(obs)[1:], rtol=1e-6)
    shifted = obs + np.array([0.3, 0.0, 0.3, 0.0], dtype=np.float32)  # body and wheel lifted together
    np.testing.assert_allclose(features(shifted, "relative"), features(obs, "relative"), rtol=1e-5)
    with pytest.raises(ValueError, match="features must be one of"):
        features(obs, "raw")


@pytest.mark.parametrize("kind", ["full", "relative"])
def test_feature_space_contains_the_features_of_every_observation(kind: str) -> None:
    env = gym.make("QuarterCarActive-v0")
    space = feature_space(env.observation_space, kind)
    corners = np.array(np.meshgrid(*[[-1, 1]] * 4)).reshape(4, -1).T * env.observation_space.high
    assert all(space.contains(features(c.astype(np.float32), kind)) for c in corners)


def test_feature_vec_env_maps_observations_and_terminal_observations() -> None:
    from stable_baselines3.common.vec_env import DummyVecEnv

    venv = FeatureVecEnv(DummyVecEnv([lambda: gym.make("QuarterCarActive-v0", episode_seconds=0.05)]))
    venv.seed(0)
    venv.reset()
    raw = gym.make("QuarterCarActive-v0", episode_seconds=0.05)
    raw_obs, _ = raw.reset(seed=0)
    infos = None
    for _ in range(5):
        _, _, dones, infos = venv.step(np.full((1, 1), 0.3, dtype=np.float32))
        raw_obs, *_ = raw.step(np.array([0.3], dtype=np.float32))
    assert dones[0]  # 5 steps of 10 ms: truncated
    np.testing.assert_allclose(infos[0]["terminal_observation"], features(raw_obs), rtol=1e-6)


def test_agent_applies_vecnormalize_statistics_as_vecnormalize_does() -> None:
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    venv = VecNormalize(FeatureVecEnv(DummyVecEnv([lambda: gym.make("QuarterCarActive-v0")])), norm_reward=False)
    venv.seed(0)
    venv.reset()
    for _ in range(50):
        venv.step(np.full((1, 1), 0.5, dtype=np.float32))
    obs = np.random.default_rng(1).normal(scale=0.05, size=(8, 4)).astype(np.float32)

    class Echo:
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            return observation, state

    agent = Agent(Echo(), obs_rms=venv.obs_rms, clip_obs=venv.clip_obs, epsilon=venv.epsilon)
    np.testing.assert_allclose(agent.transform(obs), venv.normalize_obs(features(obs)), rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_the_residual_configs_are_valid_hyperparameters_of_their_algorithm(algo: str) -> None:
    from agents.algos import CONFIG_DIR, check_hyperparams, load_hyperparams_file

    hp = default_hyperparams(algo)
    hp.update(load_hyperparams_file(CONFIG_DIR / "residual" / f"{algo}.json"))
    check_hyperparams(algo, hp)
    assert MemorySpec.from_json(hp).residual == "dlqr"


def test_every_algorithm_has_committed_defaults() -> None:
    for algo in ALGOS:
        hp = default_hyperparams(algo)
        train_opts, model_kw = split_hyperparams(hp)
        assert model_kw["policy"] == "MlpPolicy", algo
        assert train_opts["n_envs"] >= 1
        assert not any(k.startswith("_") for k in hp)


def test_load_agent_rejects_unknown_names_and_missing_files(tmp_path) -> None:
    with pytest.raises(ValueError, match="unknown agent"):
        load_agent("no-such-agent")
    with pytest.raises(FileNotFoundError):
        load_agent(tmp_path / "missing.zip")


def test_sac_and_ppo_are_shipped_with_their_records() -> None:
    assert {"sac", "ppo"} <= set(shipped_agents())
    for name in shipped_agents():
        record = json.loads((TRAINED_DIR / f"{name}.json").read_text())
        for key in SHIPPED_RECORD_KEYS:
            assert key in record, f"{name}.json lacks {key}"
        # Ran to the end (PPO rounds up to whole rollouts: 102400 steps for 100000).
        assert record["total_timesteps"] <= record["timesteps_done"] < record["total_timesteps"] + 10_000
        assert "evaluation" in record and "rms_acc" in record["evaluation"]
        assert (TRAINED_DIR / f"{name}.zip").stat().st_size < 5_000_000  # small files in git


def _paper_road_for(name: str) -> dict:
    """The paper road with the road preview and filter shipped agent ``name`` was trained with (if any)."""
    trained = json.loads((TRAINED_DIR / f"{name}.json").read_text())["env_kwargs"]
    return {k: trained[k] for k in ("preview_seconds", "filter") if trained.get(k)}


@pytest.mark.parametrize("name", shipped_agents())
def test_shipped_agent_loads_and_acts_within_bounds(name: str) -> None:
    kwargs = _paper_road_for(name)
    agent = load_agent(name, gym.make("QuarterCarActive-v0", **kwargs))  # a residual agent builds its base law
    width = gym.make("QuarterCarActive-v0", **kwargs).observation_space.shape[0]
    scale = [0.05, 0.2, 0.05, 0.5, *[0.02] * (width - 4)]
    obs = np.random.default_rng(2).normal(scale=scale, size=(32, width)).astype(np.float32)
    actions, _ = agent.predict(obs, deterministic=True)
    assert actions.shape == (32, 1)
    assert np.all(np.isfinite(actions)) and np.all(np.abs(actions) <= 1)
    # An MPC base law solves its QP to OSQP's tolerance (1e-5, baselines/mpc.py) from a solver whose
    # step size adapts from solve to solve, so a repeat agrees to that tolerance; the other laws are closed-form.
    from baselines.mpc import MPC

    mpc_base = isinstance(agent.base, MPC)
    again, _ = agent.predict(obs, deterministic=True)
    if mpc_base:
        np.testing.assert_allclose(again, actions, rtol=0, atol=5e-5)
    else:
        np.testing.assert_array_equal(actions, again)
    single, _ = agent.predict(obs[0], deterministic=True)
    np.testing.assert_allclose(single, actions[0], rtol=5e-5 if mpc_base else 1e-6, atol=5e-5 if mpc_base else 0)

    env = gym.make("QuarterCarActive-v0", **kwargs)
    o, _ = env.reset(seed=7)
    for _ in range(300):  # 3 s: up to the bump
        a, _ = agent.predict(o, deterministic=True)
        assert env.action_space.contains(a)
        o, _, terminated, _, info = env.step(a)
        assert not terminated
        assert abs(info["force"]) <= env.unwrapped.max_force


# --------------------------------------------------------------------------- #
# Model files are data: nothing in them runs unless the user says --trust-model
# --------------------------------------------------------------------------- #


class _Payload:
    """Unpickling this runs code: it writes the marker file."""

    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self):
        return (exec, (f"open({self.marker!r}, 'w').write('ran')",))


def _crafted_run(tmp_path, marker, *, pickled_stats: bool = False, bad_weights: bool = False, record: bool = True):
    """A train.py-like run directory whose model's ``data`` entry carries code (and, optionally, more)."""
    import base64
    import io
    import pickle
    import zipfile

    import torch

    run = tmp_path / "run"
    run.mkdir()
    payload = base64.b64encode(pickle.dumps(_Payload(str(marker)))).decode()
    shipped = zipfile.ZipFile(TRAINED_DIR / "sac.zip")
    weights = shipped.read("policy.pth")
    if bad_weights:
        buf = io.BytesIO()
        torch.save({"w": _Payload(str(marker))}, buf)
        weights = buf.getvalue()
    with zipfile.ZipFile(run / "best_model.zip", "w") as z:
        z.writestr("data", json.dumps({"policy_class": {":type:": "x", ":serialized:": payload}}))
        z.writestr("policy.pth", weights)
    if record:
        (run / "config.json").write_text(json.dumps(json.loads((TRAINED_DIR / "sac.json").read_text())))
    if pickled_stats:
        (run / "vecnormalize.pkl").write_bytes(pickle.dumps(_Payload(str(marker))))
    return run / "best_model.zip"


def _score(model, tmp_path, *extra: str) -> tuple[int, str]:
    from susp_gym.cli import evaluate

    out = tmp_path / "out"
    args = ["--policy", str(model), "--episodes", "1", "--no-progress", "--no-figures", "--out", str(out), *extra]
    args += ["--env-kwargs", '{"episode_seconds": 0.5}']
    try:
        code = evaluate.main(args)
    except SystemExit as exc:
        code = exc.code
    return code, str(out)


def test_a_crafted_model_is_scored_from_its_weights_without_running_its_code(tmp_path, capsys) -> None:
    marker = tmp_path / "marker"
    model = _crafted_run(tmp_path, marker)
    code, _ = _score(model, tmp_path)
    assert code == 0, capsys.readouterr().err
    assert not marker.exists()  # the cloudpickled entry was never read
    obs = np.random.default_rng(3).normal(scale=[0.05, 0.2, 0.05, 0.5], size=(16, 4)).astype(np.float32)
    np.testing.assert_array_equal(load_agent(model).predict(obs)[0], load_agent("sac").predict(obs)[0])


@pytest.mark.parametrize(
    ("kind", "message"),
    [
        ({"pickled_stats": True}, "vecnormalize.pkl"),
        ({"bad_weights": True}, "not plain weights"),
        ({"record": False}, "no training record"),
    ],
)
def test_a_model_needing_unpickling_is_refused_and_writes_nothing(tmp_path, capsys, kind, message) -> None:
    marker = tmp_path / "marker"
    model = _crafted_run(tmp_path, marker, **kind)
    code, _ = _score(model, tmp_path)
    err = capsys.readouterr().err
    assert code == 2
    assert message in err and "--trust-model" in err
    assert not marker.exists()
    assert not (tmp_path / "out").exists()  # refused before any episode or file
    with pytest.raises(ValueError, match="--trust-model"):
        load_agent(model)
    assert not marker.exists()


def test_trust_model_allows_full_loading(tmp_path, capsys) -> None:
    marker = tmp_path / "marker"
    model = _crafted_run(tmp_path, marker, pickled_stats=True)
    with pytest.raises(Exception):  # noqa: B017  (the payload is not VecNormalize: whatever it raises after running)
        load_agent(model, trust=True)
    assert marker.exists()  # what --trust-model means: the file's code ran


def test_shipped_agents_are_policy_files_without_pickles() -> None:
    import zipfile

    from agents.policy_file import META_NAME, is_policy_file

    for name in shipped_agents():
        path = TRAINED_DIR / f"{name}.zip"
        assert is_policy_file(path), name
        with zipfile.ZipFile(path) as z:
            assert set(z.namelist()) == {META_NAME, "policy.pth"}
            meta = json.loads(z.read(META_NAME))
        assert meta["algo"] == json.loads((TRAINED_DIR / f"{name}.json").read_text())["algo"]
    assert not list(TRAINED_DIR.glob("*.pkl"))


@pytest.mark.parametrize("name", ["sac", "ppo"])
def test_onnx_export_gives_the_torch_policys_actions(name: str, tmp_path, capsys) -> None:
    from agents.export import OnnxAgent, main

    out = tmp_path / f"{name}.onnx"
    assert main([name, "--onnx", str(out)]) == 0
    onnx_agent = load_agent(out)
    assert isinstance(onnx_agent, OnnxAgent)
    torch_agent = load_agent(name)
    # 10 000 observations as the policy meets them: rollouts of the agent (paper road, noise) plus spread around them.
    env = gym.make("QuarterCarActive-v0")
    seen = []
    for seed in range(3):
        o, _ = env.reset(seed=seed)
        for _ in range(1500):
            seen.append(o)
            o, _, term, trunc, _ = env.step(torch_agent.predict(o)[0])
            if term or trunc:
                break
    seen = np.array(seen, dtype=np.float32)
    rng = np.random.default_rng(0)
    spread = rng.normal(scale=[0.05, 0.2, 0.05, 0.5], size=(10_000 - len(seen), 4)).astype(np.float32)
    obs = np.concatenate([seen, spread])
    assert obs.shape == (10_000, 4)
    expected, _ = torch_agent.predict(obs)
    actual, _ = onnx_agent.predict(obs)
    assert actual.shape == expected.shape == (10_000, 1)
    np.testing.assert_allclose(actual, expected, rtol=0, atol=1e-5)
    assert np.ptp(expected) > 0.1  # a policy that acts: the comparison can fail
    single, _ = onnx_agent.predict(obs[0])
    assert single.shape == (1,)

    code, _ = _score(out, tmp_path)
    assert code == 0 and out.stem in capsys.readouterr().out


def test_policy_file_and_onnx_carry_the_normalisation_statistics(tmp_path) -> None:
    from agents.export import export_onnx
    from agents.policy_file import RunningStats
    from agents.ship import write_agent_file

    base = load_agent("ppo")
    stats = RunningStats(mean=[0.1, -0.2, 0.05, 0.3], var=[0.5, 2.0, 0.1, 4.0])
    agent = Agent(base.model, obs_rms=stats, clip_obs=3.0, feature_set=base.feature_set, name="ppo-norm")
    record = json.loads((TRAINED_DIR / "ppo.json").read_text())
    write_agent_file(agent, tmp_path / "norm.zip", "ppo", record["hyperparams"], "ppo-norm")
    again = load_agent(tmp_path / "norm.zip")
    obs = np.random.default_rng(5).normal(scale=[0.05, 0.2, 0.05, 0.5], size=(2000, 4)).astype(np.float32)
    expected, _ = agent.predict(obs)
    np.testing.assert_array_equal(again.predict(obs)[0], expected)
    assert np.abs(expected - base.predict(obs)[0]).max() > 1e-3  # the statistics matter: the test can fail
    export_onnx(again, tmp_path / "norm.onnx")
    np.testing.assert_allclose(load_agent(tmp_path / "norm.onnx").predict(obs)[0], expected, rtol=0, atol=1e-5)


# --------------------------------------------------------------------------- #
# Memory (history, previous action), the action filter and the force-rate penalty
# --------------------------------------------------------------------------- #

SHIPPED_ACTIONS = Path(__file__).parent / "data" / "shipped_actions.json"
MEMORY = MemorySpec(history=3, previous_action=True, action_filter_hz=5.0)
SHORT_ROAD = {"noise": False, "episode_seconds": 0.3}  # 30 steps; deterministic: every episode is the same


class _Constant:
    """A policy whose raw action is always ``value`` (and that records what it was shown)."""

    def __init__(self, value: float) -> None:
        self.value = value
        self.seen: list[np.ndarray] = []

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        self.seen.append(np.array(observation))
        return np.full((len(observation), 1), self.value, dtype=np.float32), state


def _sac_on(venv, seed: int = 0):
    from stable_baselines3 import SAC

    return SAC("MlpPolicy", venv, seed=seed, policy_kwargs={"net_arch": [16, 16]}, learning_starts=10**9)


def test_shipped_agents_act_as_recorded_before_the_memory_options() -> None:
    # The reference actions were recorded with the code before issue 15; the defaults must not change a bit.
    from susp_gym.evaluation import rollout

    ref = json.loads(SHIPPED_ACTIONS.read_text())
    obs = np.array(ref["observations"], dtype=np.float32)
    for name in ("sac", "ppo"):
        agent = load_agent(name)
        assert not agent.memory.stateful
        actions, state = agent.predict(obs, deterministic=True)
        # To float32's last bits: torch's CPU kernels sum in an order of their own per processor; a change of the
        # code's defaults moves the actions far more.
        np.testing.assert_allclose(actions.ravel(), np.array(ref[name], dtype=np.float32), rtol=0, atol=1e-6)
        assert state is None
        # One at a time, as the evaluation path calls it (state and episode_start passed).
        single = []
        for k, o in enumerate(obs[:20]):
            a, state = agent.predict(o, state=state, episode_start=np.array([k == 0]), deterministic=True)
            single.append(a[0])
        np.testing.assert_allclose(single, ref[name][:20], rtol=0, atol=1e-6)
    traj = rollout(gym.make("QuarterCarActive-v0", episode_seconds=0.5), load_agent("sac"), seed=0)
    assert np.ptp(traj.force) > 0


def test_memory_spec_defaults_checks_and_json() -> None:
    from agents.features import DEFAULT_DT as FEATURES_DT
    from agents.features import FILTER_MODES as FEATURES_FILTERS
    from susp_gym.envs.config import DEFAULT_DT, FILTER_MODES

    assert FEATURES_DT == DEFAULT_DT and FEATURES_FILTERS == FILTER_MODES
    assert MemorySpec().observation_kwargs() == {} and MemorySpec().filter == "known_road"
    seer = MemorySpec(preview=50, filter="road_free")
    assert seer.observation_kwargs() == {"preview_seconds": 0.5, "filter": "road_free"}
    assert MemorySpec.from_json(seer.to_json(), filter="known_road") == seer  # the spec's own filter wins
    assert MemorySpec.from_json({}, filter="road_free").filter == "road_free"  # a record from before it was kept
    spec = MemorySpec()
    assert not spec.stateful and spec.n_inputs() == 4 and spec.filter_gain == 1.0
    assert MEMORY.stateful and MEMORY.n_inputs() == 13 and MEMORY.n_inputs("relative") == 10
    assert MemorySpec.from_json(MEMORY.to_json()) == MEMORY
    assert MemorySpec.from_json({"history": 2, "learning_rate": 1e-3}, dt=0.005) == MemorySpec(history=2, dt=0.005)
    for bad, match in [
        ({"filter": "none"}, r"filter must be one of \['known_road', 'road_free', 'road_preview'\]"),
        ({"history": 0}, "history must be an integer >= 1"),
        ({"history": 2.5}, "history"),
        ({"previous_action": 1}, "previous_action must be true or false"),
        ({"action_filter_hz": 0}, "action_filter_hz must be null"),
        ({"action_filter_hz": "5"}, "action_filter_hz"),
    ]:
        with pytest.raises(ValueError, match=match):
            MemorySpec.from_json(bad)


def test_memory_stacks_oldest_first_appends_the_applied_action_and_resets_rows() -> None:
    from agents.features import AgentMemory

    mem = AgentMemory(MemorySpec(history=2, previous_action=True), n=2, n_features=1)
    x = mem.observe(np.array([[1.0], [10.0]]))
    np.testing.assert_array_equal(x, [[0, 1, 0], [0, 10, 0]])  # zero-padded history, no force yet
    np.testing.assert_array_equal(mem.apply(np.array([[0.5], [3.0]])), [[0.5], [1.0]])  # clipped to [-1, 1]
    np.testing.assert_array_equal(mem.peek(np.array([5.0]), 0), [1, 5, 0.5])
    x = mem.observe(np.array([[2.0], [20.0]]))
    np.testing.assert_array_equal(x, [[1, 2, 0.5], [10, 20, 1]])
    mem.reset(np.array([False, True]))
    np.testing.assert_array_equal(mem.observe(np.array([[3.0], [30.0]])), [[2, 3, 0.5], [0, 30, 0]])


@pytest.mark.parametrize("hz", [1.0, 5.0])
def test_action_filter_turns_a_step_into_an_exponential_with_its_time_constant(hz: float) -> None:
    import math

    spec = MemorySpec(action_filter_hz=hz, dt=0.01)
    agent = Agent(_Constant(1.0), memory=spec)
    obs = np.zeros((3, 4), dtype=np.float32)
    state, applied = None, []
    for k in range(100):
        a, state = agent.predict(obs, state=state, episode_start=np.full(3, k == 0))
        applied.append(a[:, 0])
    k = np.arange(1, 101)
    tau = 1 / (2 * math.pi * hz)
    np.testing.assert_allclose(np.array(applied), np.repeat((1 - np.exp(-k * 0.01 / tau))[:, None], 3, 1), atol=1e-6)
    # Off: the raw action, clipped, at once.
    a, _ = Agent(_Constant(3.0), memory=MemorySpec(history=2)).predict(obs)
    np.testing.assert_array_equal(a, np.ones((3, 1), dtype=np.float32))


def test_stateful_predict_keeps_its_memory_in_the_state_and_resets_on_episode_start() -> None:
    policy = _Constant(0.5)
    agent = Agent(policy, memory=MEMORY)
    o1, o2 = np.full((2, 4), 0.01, dtype=np.float32), np.full((2, 4), 0.02, dtype=np.float32)
    a1, s1 = agent.predict(o1)  # state None: fresh memory
    a2, s2 = agent.predict(o2, state=s1, episode_start=np.array([False, True]))
    assert s2 is not s1 and np.all(s1.history[:, :-1] == 0)  # the state passed in is untouched
    seen = policy.seen[-1]
    np.testing.assert_allclose(seen[0, 4:8], features(o1[0]), atol=1e-7)  # row 0 remembers o1 and its applied action
    assert seen[0, -1] == a1[0, 0] > 0
    np.testing.assert_array_equal(seen[1, :8], 0)  # row 1 started again: zeros, no force
    assert seen[1, -1] == 0 and a2[1, 0] == a1[1, 0]
    with pytest.raises(ValueError, match="AgentMemory"):
        agent.predict(o1, state=("lstm", 0))
    with pytest.raises(ValueError, match="2 car"):
        agent.predict(o1[:1], state=s2)
    single, state = agent.predict(o1[0])
    assert single.shape == (1,) and state.n == 1


@pytest.mark.parametrize("batched", [False, True])
def test_training_wrapper_and_evaluation_agent_apply_the_same_memory(batched: bool) -> None:
    # The training side (FeatureVecEnv, n_envs = 1 on DummyVecEnv or 2 on the batched env) and the evaluation
    # side (Agent.predict through rollout) give the same observations and forces, episode after episode.
    from stable_baselines3.common.env_util import make_vec_env

    from susp_gym.evaluation import rollout
    from susp_gym.sb3 import make_sb3_vec_env

    if batched:
        inner = make_sb3_vec_env(2, seed=0, info_keys=("force",), **SHORT_ROAD)
    else:
        inner = make_vec_env(lambda: gym.make("QuarterCarActive-v0", **SHORT_ROAD), n_envs=1, seed=0)
    venv = FeatureVecEnv(inner, memory=MEMORY)
    assert venv.observation_space.shape == (13,)
    model = _sac_on(venv)
    x = venv.reset()
    forces, inputs, terminal = [], [], None
    for _ in range(65):  # two episodes and a bit: the memory must restart with each
        raw, _ = model.predict(x, deterministic=True)
        inputs.append(x[0].copy())
        x, _, dones, infos = venv.step(raw)
        forces.append(infos[0]["force"])
        if dones[0] and terminal is None:
            terminal = infos[0]["terminal_observation"]
    agent = Agent(model, memory=MEMORY)
    policy_inputs = []
    original = agent.model.predict

    def spy(obs, **kw):
        policy_inputs.append(np.array(obs[0]))
        return original(obs, **kw)

    agent.model.predict = spy
    traj = rollout(gym.make("QuarterCarActive-v0", **SHORT_ROAD), agent, seed=0)
    assert len(traj.force) == 30 and np.ptp(traj.force) > 1
    tol = 1e-3 if batched else 0  # a batch of 2 in the network rounds differently from a batch of 1
    for start in (0, 30):
        np.testing.assert_allclose(forces[start : start + 30], traj.force, rtol=0, atol=tol)
        np.testing.assert_allclose(np.array(inputs[start : start + 30]), np.array(policy_inputs), rtol=0, atol=1e-6)
    assert terminal.shape == (13,) and terminal[-1] == np.float32(traj.force[-1] / 3000.0)


def test_force_rate_penalty_is_subtracted_from_the_training_reward_only() -> None:
    from stable_baselines3.common.vec_env import DummyVecEnv

    def make():
        return DummyVecEnv([lambda: gym.make("QuarterCarActive-v0", **SHORT_ROAD)])

    plain, penalised = FeatureVecEnv(make()), FeatureVecEnv(make(), force_rate_penalty=2.0)
    for v in (plain, penalised):
        v.seed(0)
        v.reset()
    actions = [0.0, 0.5, 0.5, -0.25, 2.0]  # the last is clipped to 1 before it is differenced
    applied = [0.0, *np.clip(actions, -1, 1)]
    for k, a in enumerate(actions):
        act = np.full((1, 1), a, dtype=np.float32)
        _, r0, _, _ = plain.step(act)
        _, r1, _, _ = penalised.step(act)
        np.testing.assert_allclose(r0 - r1, 2.0 * (applied[k + 1] - applied[k]) ** 2, rtol=1e-6, atol=1e-7)
    with pytest.raises(ValueError, match="force_rate_penalty"):
        FeatureVecEnv(make(), force_rate_penalty=-1.0)


def test_a_stateful_agent_round_trips_through_a_policy_file_and_onnx(tmp_path) -> None:
    from stable_baselines3.common.env_util import make_vec_env

    from agents.export import OnnxAgent, export_onnx
    from agents.ship import write_agent_file
    from susp_gym.evaluation import rollout

    env_kwargs = {"episode_seconds": 1.0}
    venv = FeatureVecEnv(make_vec_env(lambda: gym.make("QuarterCarActive-v0", **env_kwargs), 1, seed=0), memory=MEMORY)
    agent = Agent(_sac_on(venv, seed=1), memory=MEMORY, name="mem")
    write_agent_file(agent, tmp_path / "mem.zip", "sac", {"policy_kwargs": {"net_arch": [16, 16]}}, "mem")
    again = load_agent(tmp_path / "mem.zip")
    assert again.memory == MEMORY
    export_onnx(again, tmp_path / "mem.onnx")
    onnx_agent = load_agent(tmp_path / "mem.onnx")
    assert isinstance(onnx_agent, OnnxAgent) and onnx_agent.memory == MEMORY
    expected = rollout(gym.make("QuarterCarActive-v0", **env_kwargs), agent, seed=4).force
    assert np.ptp(expected) > 1  # a policy that acts: the comparisons can fail
    np.testing.assert_array_equal(rollout(gym.make("QuarterCarActive-v0", **env_kwargs), again, seed=4).force, expected)
    actual = rollout(gym.make("QuarterCarActive-v0", **env_kwargs), onnx_agent, seed=4).force
    np.testing.assert_allclose(actual, expected, rtol=0, atol=0.01)  # N, of 3000: float rounding only
    # Batched, with a row restarting mid-way, as rollout_batch drives it.
    obs = np.random.default_rng(6).normal(scale=[0.05, 0.2, 0.05, 0.5], size=(5, 3, 4)).astype(np.float32)
    states = [None, None]
    for k, o in enumerate(obs):
        start = np.array([k == 0, k == 0 or k == 3, k == 0])
        outs = []
        for i, a in enumerate((again, onnx_agent)):
            act, states[i] = a.predict(o, state=states[i], episode_start=start)
            outs.append(act)
        np.testing.assert_allclose(outs[1], outs[0], rtol=0, atol=1e-5)


RESIDUAL = MemorySpec(residual="dlqr", residual_scale=0.25)


def test_a_residual_agent_with_a_silent_network_is_its_base_law_and_shifts_by_its_scale() -> None:
    # Network output 0: the closed loop is dlqr's (the body-height memory included); output 1: +0.25 of full force.
    from baselines import DLQR
    from susp_gym.evaluation import rollout

    env = gym.make("QuarterCarActive-v0", episode_seconds=3.0)
    base = rollout(env, DLQR.from_env(env), seed=2)
    silent = rollout(env, Agent(_Constant(0.0), memory=RESIDUAL).with_env(env), seed=2)
    assert np.ptp(base.force) > 100
    np.testing.assert_array_equal(silent.force, base.force)
    obs = np.random.default_rng(0).normal(scale=[0.05, 0.2, 0.05, 0.5], size=(50, 4))
    law = DLQR.from_env(env)
    expected, state = [], None
    for k, o in enumerate(obs):
        a, state = law.predict(o, state=state, episode_start=np.array([k == 0]))
        expected.append(np.clip(a[0] + 0.25 * 1.0, -1, 1))
    pushed, state = Agent(_Constant(3.0), memory=RESIDUAL).with_env(env), None  # 3.0 is clipped to 1 first
    got = []
    for k, o in enumerate(obs):
        a, state = pushed.predict(o, state=state, episode_start=np.array([k == 0]))
        got.append(a[0])
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-6)


def test_residual_training_wrapper_and_agent_drive_the_same_forces() -> None:
    from stable_baselines3.common.env_util import make_vec_env

    from agents.features import base_law
    from susp_gym.evaluation import rollout

    env = gym.make("QuarterCarActive-v0", **SHORT_ROAD)
    inner = make_vec_env(lambda: gym.make("QuarterCarActive-v0", **SHORT_ROAD), n_envs=1, seed=0)
    venv = FeatureVecEnv(inner, memory=RESIDUAL, base=base_law(RESIDUAL, env))
    model = _sac_on(venv, seed=3)
    x, forces = venv.reset(), []
    for _ in range(60):  # two episodes: the base law's memory restarts with each
        raw, _ = model.predict(x, deterministic=True)
        x, _, _, infos = venv.step(raw)
        forces.append(infos[0]["force"])
    traj = rollout(env, Agent(model, memory=RESIDUAL).with_env(env), seed=0)
    assert np.ptp(traj.force) > 1
    for start in (0, 30):
        np.testing.assert_allclose(forces[start : start + 30], traj.force, rtol=0, atol=1e-9)


def test_residual_agents_check_their_base_law_and_refuse_onnx(tmp_path) -> None:
    from agents.export import export_onnx
    from agents.features import AgentMemory, base_law
    from agents.ship import write_agent_file

    with pytest.raises(ValueError, match="residual_scale"):
        MemorySpec(residual="dlqr", residual_scale=0.0)
    with pytest.raises(ValueError, match="residual must be null or one of"):
        base_law(MemorySpec(residual="nope"), gym.make("QuarterCarActive-v0"))
    with pytest.raises(ValueError, match="needs the env"):
        base_law(RESIDUAL, None)
    with pytest.raises(ValueError, match="base law"):
        AgentMemory(RESIDUAL, 1, 4)
    with pytest.raises(ValueError, match="with_env"):
        Agent(_Constant(0.0), memory=RESIDUAL).predict(np.zeros(4))
    assert RESIDUAL.stateful and MemorySpec.from_json(RESIDUAL.to_json()) == RESIDUAL
    # The base law's ride weights: only for a dlqr-family base, only its fields, checked before any run.
    tuned = MemorySpec(residual="mpc-preview", residual_weights={"acc": 30, "tire": 1e6})
    assert MemorySpec.from_json(tuned.to_json()) == tuned and tuned.residual_weights == {"acc": 30.0, "tire": 1e6}
    law = base_law(tuned, gym.make("QuarterCarActive-v0", preview_seconds=0.1))
    assert (law.name, law.weights.acc, law.weights.tire, law.weights.deflection) == ("mpc-preview", 30.0, 1e6, 1e4)
    for bad, match in (
        ({"residual": "lqr", "residual_weights": {"acc": 3}}, "dlqr-family"),
        ({"residual_weights": {"acc": 3}}, "give residual too"),
        ({"residual": "dlqr", "residual_weights": {"q1": 3}}, r"unknown residual_weights key\(s\) \['q1'\]"),
        ({"residual": "dlqr", "residual_weights": {"acc": -3}}, "acc weight must be finite and > 0"),
        ({"residual": "dlqr", "residual_weights": [3]}, "non-empty JSON object"),
    ):
        with pytest.raises(ValueError, match=match):
            MemorySpec.from_json(bad)
    # Through a policy file: the spec comes back, and the base law is built from the env it is handed.
    env = gym.make("QuarterCarActive-v0", episode_seconds=1.0)
    from stable_baselines3.common.env_util import make_vec_env

    venv = FeatureVecEnv(make_vec_env(lambda: env, 1, seed=0), memory=RESIDUAL, base=base_law(RESIDUAL, env))
    agent = Agent(_sac_on(venv, seed=1), memory=RESIDUAL, name="res")
    write_agent_file(agent, tmp_path / "res.zip", "sac", {"policy_kwargs": {"net_arch": [16, 16]}}, "res")
    again = load_agent(tmp_path / "res.zip", gym.make("QuarterCarActive-v0"))
    assert again.memory == RESIDUAL and again.base is not None
    o = np.array([0.01, 0.1, 0.0, -0.2])
    np.testing.assert_array_equal(again.predict(o)[0], agent.with_env(env).predict(o)[0])
    with pytest.raises(ValueError, match="not exported to ONNX"):
        export_onnx(again, tmp_path / "res.onnx")
    from agents.export import main as export_main

    with pytest.raises(SystemExit) as exit_info:  # the command line: one line on stderr, no traceback
        export_main([str(tmp_path / "res.zip"), "--onnx", str(tmp_path / "res.onnx")])
    assert exit_info.value.code == 2 and not (tmp_path / "res.onnx").exists()


PREVIEW_ROAD = {"episode_seconds": 1.0, "preview_seconds": 0.05}  # 5 samples of the road ahead, 2 mm noise


def test_preview_features_append_the_scaled_road_ahead_and_refuse_a_mismatch() -> None:
    from stable_baselines3.common.vec_env import DummyVecEnv

    from agents.features import PREVIEW_SCALE, feature_matrix

    env = gym.make("QuarterCarActive-v0", **{**PREVIEW_ROAD, "episode_seconds": 4.0})
    obs, _ = env.reset(seed=0)
    for _ in range(380):  # to 3.8 s: the paper road's bump (from 3.5 s) is under the preview
        obs, *_ = env.step(np.zeros(1, dtype=np.float32))
    assert obs.shape == (9,) and np.ptp(obs[4:]) > 1e-3  # the road ahead rises
    f = features(obs, preview=5)
    np.testing.assert_allclose(f, np.concatenate([features(obs[:4]), obs[4:] / PREVIEW_SCALE]), rtol=1e-6)
    assert feature_matrix("full", 5).shape == (9, 9) and MemorySpec(preview=5).n_inputs() == 9
    assert MemorySpec(preview=5, history=2, previous_action=True).n_inputs("relative") == 2 * 8 + 1
    space = feature_space(env.observation_space)
    corners = np.array([env.observation_space.high, env.observation_space.low])
    assert space.shape == (9,) and all(space.contains(features(c, preview=5)) for c in corners)
    with pytest.raises(ValueError, match="preview_seconds / dt must match"):
        features(obs)  # an agent without preview on an env with one
    with pytest.raises(ValueError, match="preview_seconds / dt must match"):
        features(obs[:4], preview=5)
    with pytest.raises(ValueError, match="the agent's memory spec says 0"):
        FeatureVecEnv(DummyVecEnv([lambda: gym.make("QuarterCarActive-v0", **PREVIEW_ROAD)]))
    with pytest.raises(ValueError, match="preview must be an integer >= 0"):
        MemorySpec(preview=-1)


@pytest.mark.parametrize(
    "spec",
    [MemorySpec(preview=5), MemorySpec(preview=5, history=2, previous_action=True, action_filter_hz=8.0)],
    ids=["stateless", "memory"],
)
def test_a_preview_agent_drives_the_same_forces_in_training_evaluation_its_file_and_onnx(spec, tmp_path) -> None:
    from stable_baselines3.common.env_util import make_vec_env

    from agents.export import export_onnx
    from agents.ship import write_agent_file
    from susp_gym.evaluation import rollout

    def make():
        return gym.make("QuarterCarActive-v0", **PREVIEW_ROAD)

    venv = FeatureVecEnv(make_vec_env(make, 1, seed=0), memory=spec)
    model = _sac_on(venv, seed=5)
    venv.seed(0)  # SB3 reseeds the env with the model's seed: back to the rollout's, the noise and preview's too
    x, forces = venv.reset(), []
    for _ in range(100):
        raw, _ = model.predict(x, deterministic=True)
        x, _, _, infos = venv.step(raw)
        forces.append(infos[0]["force"])
    agent = Agent(model, memory=spec, name="preview")
    traj = rollout(make(), agent, seed=0)
    assert np.ptp(traj.force) > 1
    np.testing.assert_allclose(forces, traj.force, rtol=0, atol=1e-9)
    # The network sees the preview: the same estimate with another road ahead gets another action.
    o = np.zeros(9, dtype=np.float32)
    ahead = o.copy()
    ahead[4:] = 0.05
    assert abs(agent.predict(ahead)[0][0] - agent.predict(o)[0][0]) > 1e-4
    write_agent_file(agent, tmp_path / "p.zip", "sac", {"policy_kwargs": {"net_arch": [16, 16]}}, "preview")
    again = load_agent(tmp_path / "p.zip")
    assert again.memory == spec
    np.testing.assert_array_equal(rollout(make(), again, seed=0).force, traj.force)
    export_onnx(again, tmp_path / "p.onnx")
    onnx_agent = load_agent(tmp_path / "p.onnx")
    np.testing.assert_allclose(rollout(make(), onnx_agent, seed=0).force, traj.force, rtol=0, atol=0.01)
    with pytest.raises(ValueError, match=r"shape \(9,\)"):
        onnx_agent.predict(np.zeros(4, dtype=np.float32))
    with pytest.raises(ValueError, match="preview_seconds / dt must match"):
        rollout(gym.make("QuarterCarActive-v0", episode_seconds=1.0), again, seed=0)


@pytest.mark.parametrize("name", ["ppo", "ppo-residual"])
def test_an_agent_without_preview_ignores_the_preview_an_env_gives(name: str, tmp_path) -> None:
    # The preview's noise has its own stream: the car, its sensors and so the forces are those of the plain env.
    from agents.export import export_onnx
    from susp_gym.evaluation import rollout

    plain, with_preview = {"episode_seconds": 2.0}, {"episode_seconds": 2.0, "preview_seconds": 0.3}
    agent = load_agent(name)
    forces = rollout(
        gym.make("QuarterCarActive-v0", **plain), agent.with_env(gym.make("QuarterCarActive-v0", **plain)), seed=3
    ).force
    env = gym.make("QuarterCarActive-v0", **with_preview)
    assert env.observation_space.shape == (34,)
    np.testing.assert_array_equal(rollout(env, agent.with_env(env), seed=3).force, forces)
    if name == "ppo":
        export_onnx(agent, tmp_path / "a.onnx")
        onnx_forces = rollout(
            gym.make("QuarterCarActive-v0", **with_preview), load_agent(tmp_path / "a.onnx"), seed=3
        ).force
        np.testing.assert_allclose(onnx_forces, forces, rtol=0, atol=0.01)


def test_an_agent_drives_only_the_observation_it_was_trained_on() -> None:
    from agents.agent import record_memory

    # The road-free filter's estimate has the shape and bounds of the known-road one: only this check tells them apart.
    tire = {"preview_seconds": 0.5, "filter": "road_free"}
    assert (
        gym.make("QuarterCarActive-v0", **tire).observation_space
        == gym.make("QuarterCarActive-v0", preview_seconds=0.5).observation_space
    )
    agent = load_agent("ppo-preview-tire")
    assert agent.memory.observation_kwargs() == tire
    with pytest.raises(ValueError, match=r"observes the 'road_free' filter's estimate; .* with filter='road_free'"):
        agent.with_env(gym.make("QuarterCarActive-v0", preview_seconds=0.5))
    with pytest.raises(ValueError, match=r"a 0\.5 s road preview; .*, 0 preview samples\): .* preview_seconds=0\.5"):
        agent.with_env(gym.make("QuarterCarActive-v0", filter="road_free"))
    with pytest.raises(ValueError, match=r"preview at dt = 0\.01 s; .*: make the env with preview_seconds=0\.5, dt"):
        agent.with_env(gym.make("QuarterCarActive-v0", filter="road_free", preview_seconds=1.0, dt=0.02))  # 50 too
    with pytest.raises(ValueError, match="observes the 'known_road' filter's estimate; this env's differs"):
        load_agent("ppo-preview", gym.make("QuarterCarActive-v0", **tire))
    # The road-preview filter's estimate has the road-free one's coordinates, but is another filter's.
    with pytest.raises(ValueError, match=r"this env's differs \(filter 'road_preview'.*with filter='road_free'"):
        agent.with_env(gym.make("QuarterCarActive-v0", preview_seconds=0.5, filter="road_preview"))
    bound = agent.with_env(gym.make("QuarterCarActive-v0", **tire))
    assert bound.base is not None and bound.base.filter_mode == "road_free"
    # A run record from before the memory kept the filter: the training env's filter is the agent's.
    old = {"memory": {"residual": "dlqr", "preview": 50}, "env_kwargs": tire}
    assert record_memory(old).filter == "road_free"
    assert record_memory({"memory": {"residual": "dlqr"}, "env_kwargs": {}}).filter == "known_road"


def test_an_exported_road_free_agent_carries_its_filter_and_refuses_the_other(tmp_path) -> None:
    import copy

    from agents.export import OnnxAgent, export_onnx

    agent = copy.copy(load_agent("ppo"))
    agent.memory = MemorySpec(filter="road_free")  # stateless: the metadata is written for the filter alone
    out = export_onnx(agent, tmp_path / "free.onnx")
    onnx_agent = OnnxAgent(out)
    assert onnx_agent.memory == MemorySpec(filter="road_free")
    assert onnx_agent.with_env(gym.make("QuarterCarActive-v0", filter="road_free")) is onnx_agent
    with pytest.raises(ValueError, match="free observes the 'road_free' filter's estimate"):
        onnx_agent.with_env(gym.make("QuarterCarActive-v0"))
    plain = OnnxAgent(export_onnx(load_agent("ppo"), tmp_path / "plain.onnx"))
    assert plain.memory == MemorySpec()  # every export says what it observes
    with pytest.raises(ValueError, match="plain observes the 'known_road' filter's estimate"):
        plain.with_env(gym.make("QuarterCarActive-v0", filter="road_free"))
    from susp_gym.cli import evaluate

    assert evaluate.observation_options(str(out), {}) == {"filter": "road_free"}  # evaluate.py gives it its filter


def test_observation_needs_name_what_differs_and_nothing_else() -> None:
    from agents.features import observation_needs

    free = MemorySpec(filter="road_free")  # no preview: one the env gives is ignored, at any dt
    assert observation_needs(free, "road_free", 50, 0.01) == {} and observation_needs(free, "road_free", 0, 0.02) == {}
    assert observation_needs(free, "known_road", 50, 0.01) == {"filter": "road_free"}
    seer = MemorySpec(preview=50)
    assert observation_needs(seer, "known_road", 50, 0.01) == {}
    assert observation_needs(seer, "known_road", 0, 0.01) == {"preview_seconds": 0.5}
    assert observation_needs(seer, "known_road", 50, 0.02) == {"preview_seconds": 0.5, "dt": 0.01}
    assert seer.observation_kwargs() == {"preview_seconds": 0.5}
