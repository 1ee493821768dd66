"""The training distribution of roads, ``road="mix"``: seeding, ranges, what it reports, checkers, bad options."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

from susp_gym.envs.config import EnvConfig
from susp_gym.road import MIX_CLASSES, MIX_EVENTS, MIX_HEIGHT, MIX_LENGTH, MIX_SPEED, MixRoad, build_road

ZERO = np.zeros(1, dtype=np.float32)


def make(**kwargs):
    return gym.make("QuarterCarActive-v0", road="mix", **kwargs)


def first_steps(env, seed, n=50):
    obs, info = env.reset(seed=seed)
    out = [obs]
    for _ in range(n):
        out.append(env.step(ZERO)[0])
    return np.array(out), info


def test_same_seed_same_road_different_seeds_differ():
    env = make()
    a, ia = first_steps(env, 3)
    b, ib = first_steps(env, 3)
    _, ic = first_steps(env, 4)
    np.testing.assert_array_equal(a, b)
    assert ia["road_draw"] == ib["road_draw"]
    assert ia["road_draw"] != ic["road_draw"]
    z = env.unwrapped.config.road.height(np.linspace(0, 15, 301))
    env.reset(seed=3)
    assert not np.allclose(z, env.unwrapped.config.road.height(np.linspace(0, 15, 301)))  # seed 4's road


def test_a_new_road_at_every_reset():
    env = make()
    env.reset(seed=0)
    draws = [env.reset()[1]["road_draw"] for _ in range(5)]
    assert len({(d["class"], d["speed"]) for d in draws}) == 5


def test_draws_stay_in_the_declared_ranges():
    road = MixRoad()
    rng = np.random.default_rng(0)
    classes, speeds, counts, events = [], [], [], []
    for _ in range(300):
        road.reset(rng)
        d = road.draw_info()
        classes.append(d["class"])
        speeds.append(d["speed"])
        counts.append(len(d["events"]))
        events += d["events"]
    assert set(classes) == set(MIX_CLASSES)
    assert MIX_SPEED[0] <= min(speeds) and max(speeds) <= MIX_SPEED[1]
    assert max(speeds) - min(speeds) > 0.9 * (MIX_SPEED[1] - MIX_SPEED[0])
    assert set(counts) == set(range(MIX_EVENTS[0], MIX_EVENTS[1] + 1))
    assert {e["kind"] for e in events} == {"bump", "pothole"}
    for e in events:
        assert MIX_HEIGHT[0] <= e["height"] <= MIX_HEIGHT[1]
        assert MIX_LENGTH[0] <= e["length"] <= MIX_LENGTH[1]
        assert road.fade_in <= e["start"]
    # Each event lies whole on the road, after the fade-in.
    for _ in range(20):
        road.reset(rng)
        d = road.draw_info()
        for e in d["events"]:
            assert e["start"] + e["length"] / d["speed"] <= road.duration + 1e-12


def _lengths(road: MixRoad, draws: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(draws):
        road.reset(rng)
        out += [e["length"] for e in road.draw_info()["events"]]
    return np.array(out)


def test_log_lengths_are_log_uniform_and_uniform_ones_are_not():
    # Over lengths 1-100 m a log-uniform draw puts half the events below 10 m and a
    # quarter below sqrt(10) m; a uniform one puts 9/99 below 10 m.
    options = {"classes": ("A",), "events": (3, 3), "length": (1.0, 100.0)}
    log = _lengths(MixRoad(length_scale="log", **options), 600, seed=5)
    lin = _lengths(MixRoad(**options), 600, seed=5)
    assert log.size == lin.size == 1800
    assert log.min() >= 1.0 and log.max() <= 100.0
    assert np.mean(log < 10.0) == pytest.approx(0.5, abs=0.04)  # 3.4 standard errors
    assert np.mean(log < np.sqrt(10.0)) == pytest.approx(0.25, abs=0.04)
    assert np.mean(np.log10(log)) == pytest.approx(1.0, abs=0.05)
    assert np.mean(lin < 10.0) == pytest.approx(9 / 99, abs=0.03)
    # The scale changes only the lengths: the same generator draws the same classes,
    # speeds, counts and kinds, so a default road's draws are what they were.
    a, b = MixRoad(length_scale="log", **options), MixRoad(**options)
    a.reset(np.random.default_rng(9))
    b.reset(np.random.default_rng(9))
    da, db = a.draw_info(), b.draw_info()
    assert (da["class"], da["speed"]) == (db["class"], db["speed"])
    assert [e["kind"] for e in da["events"]] == [e["kind"] for e in db["events"]]
    assert [e["height"] for e in da["events"]] == [e["height"] for e in db["events"]]


def test_a_long_event_lies_whole_on_the_road():
    env = make(road_options={"classes": ["A"], "events": [3, 3], "length": [50.0, 100.0], "length_scale": "log"})
    for seed in range(10):
        _, info = env.reset(seed=seed)
        d = info["road_draw"]
        for e in d["events"]:
            assert 50.0 <= e["length"] <= 100.0
            assert e["start"] >= 1.0 and e["start"] + e["length"] / d["speed"] <= 15.0 + 1e-12


def test_an_event_is_on_the_road_where_it_says():
    road = MixRoad(classes=("A",), events=(1, 1), height=(0.1, 0.1), pothole_fraction=0.0)
    road.reset(np.random.default_rng(1))
    e = road.draw_info()["events"][0]
    mid = e["start"] + 0.5 * e["length"] / road.speed
    iso = road._iso.height(np.array([mid]))[0]
    assert road.height(np.array([mid]))[0] - iso == pytest.approx(0.1)
    assert e["kind"] == "bump"


def test_options_narrow_the_distribution():
    road = build_road("mix", options={"classes": ("D",), "speed": (12.0, 12.0), "events": (0, 0)})
    road.reset(np.random.default_rng(2))
    assert road.draw_info() == {"class": "D", "speed": 12.0, "events": []}


def test_batched_env_draws_per_car_as_the_single_env():
    n, seed = 3, 10
    envs = gym.make_vec(
        "QuarterCarActive-v0", num_envs=n, vectorization_mode="vector_entry_point", road="mix", episode_seconds=3.0
    )
    obs, info = envs.reset(seed=seed)
    assert info["_road_draw"].all()
    singles = [make(episode_seconds=3.0) for _ in range(n)]
    for i, e in enumerate(singles):
        o, si = e.reset(seed=seed + i)
        np.testing.assert_array_equal(obs[i], o)
        assert info["road_draw"][i] == si["road_draw"]
    done = np.zeros(n, dtype=bool)
    for _ in range(310):  # through an autoreset: a new road per car
        obs, _, term, trunc, info = envs.step(np.zeros((n, 1), dtype=np.float32))
        for i, e in enumerate(singles):
            if done[i]:
                o, si = e.reset()
                assert info["_road_draw"][i] and info["road_draw"][i] == si["road_draw"]
            else:
                o = e.step(ZERO)[0]
            np.testing.assert_array_equal(obs[i], o)
        done = term | trunc


def test_checkers_clean():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(make().unwrapped, skip_render_check=True)
        sb3_check_env(make(), warn=True)


def test_other_roads_report_no_draw():
    _, info = gym.make("QuarterCarActive-v0", road="iso8608-C").reset(seed=0)
    assert "road_draw" not in info


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"speeds": (10, 20)}, r"road_options \['speeds'\] are not options of a mix road"),
        ({"classes": ("A", "Z")}, "classes must be a non-empty sequence"),
        ({"classes": ()}, "classes must be a non-empty sequence"),
        ({"classes": "AB"}, "classes must be a non-empty sequence"),
        ({"speed": (30.0, 10.0)}, "speed must have low <= high"),
        ({"speed": (0.0, 10.0)}, r"speed\[0\] must be a finite number > 0"),
        ({"speed": 20.0}, r"speed must be a pair \(low, high\)"),
        ({"speed": (10.0, 70.0)}, r"road_options\['speed'\] must be <= 60"),
        ({"height": (0.02, float("nan"))}, r"height\[1\] must be a finite number > 0"),
        ({"length": (-1.0, 2.0)}, r"length\[0\] must be a finite number > 0"),
        ({"events": (2, 1)}, "events must be a pair of integers"),
        ({"events": (0, 1.5)}, "events must be a pair of integers"),
        ({"events": (0, 100)}, "events must be a pair of integers"),
        ({"pothole_fraction": 1.5}, "pothole_fraction must be a probability"),
        ({"method": "fft"}, "method must be one of"),
        ({"length_scale": "logarithmic"}, r"length_scale must be one of \['uniform', 'log'\]"),
        ({"length": (0.01, 0.01)}, "the shortest event"),
    ],
)
def test_bad_options_raise(options, message):
    with pytest.raises(ValueError, match=message):
        EnvConfig(road="mix", road_options=options)


def test_the_env_speed_is_refused_and_short_episodes_too():
    with pytest.raises(ValueError, match="road='mix' draws its speed"):
        EnvConfig(road="mix", speed=15.0)
    with pytest.raises(ValueError, match="cannot hold its longest event"):
        EnvConfig(road="mix", episode_seconds=1.2)
    EnvConfig(road="mix", episode_seconds=1.2, road_options={"events": (0, 0)})  # no events: any length


def test_the_half_car_rear_wheel_follows_at_the_drawn_speed():
    env = gym.make("HalfCarActive-v0", road="mix", road_options={"events": (0, 0)})
    env.reset(seed=1)
    base = env.unwrapped
    cfg = base.config
    speed = cfg.road.speed
    assert speed != 20.0
    delay = cfg.params.wheelbase / speed
    t = np.array([2.0, 5.0, 9.0])
    front, rear = cfg.road.height(t), cfg.road.height(t - delay)
    grid = cfg.road_grid()
    roads = base._batch.roads[base._batch.road_index[0]]
    np.testing.assert_allclose(np.interp(t, grid, roads[0]), front, atol=1e-9)
    np.testing.assert_allclose(np.interp(t, grid, roads[1]), rear, atol=1e-9)
