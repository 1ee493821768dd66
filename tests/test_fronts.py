"""Comfort-travel fronts: the families' sweeps, the gap to the oracle, ``evaluate.py --front``."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from agents.agent import TRAINED_DIR
from baselines import CONTROLLERS, LQR
from baselines.lqr import RideWeights
from susp_gym import fronts
from susp_gym.cli import evaluate
from susp_gym.evaluation import evaluate as evaluate_policy

SHORT = {"episode_seconds": 6.0}  # the paper road's bump is at 5 s
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _oracle(bounds, rms, converged=None):
    pts = []
    for i, (b, r) in enumerate(zip(bounds, rms, strict=True)):
        ok = True if converged is None else converged[i]
        pts.append(fronts.FrontPoint(f"o{b}", b, {"rms_acc": r, "peak_rsd": b, "admissible": ok}))
    return fronts.Front("oracle", "oracle", points=pts)


def test_gap_interpolates_the_frontier_at_the_policys_peak_rsd():
    oracle = _oracle([0.1, 0.2, 0.4], [0.20, 0.10, 0.05])
    assert fronts.gap(0.20, 0.1, oracle) == pytest.approx(1.0)
    assert fronts.gap(0.30, 0.15, oracle) == pytest.approx(0.30 / 0.15)  # halfway: 0.15
    assert fronts.gap(0.10, 0.3, oracle) == pytest.approx(0.10 / 0.075)
    # Beyond the largest bound the last point (a lower bound of the gap); below the smallest: undefined.
    assert fronts.gap(0.10, 0.9, oracle) == pytest.approx(2.0)
    assert math.isnan(fronts.gap(0.30, 0.05, oracle))
    # A point that did not converge is not used.
    oracle = _oracle([0.1, 0.2, 0.4], [0.20, 0.10, 0.05], converged=[True, False, True])
    assert fronts.gap(0.30, 0.2, oracle) == pytest.approx(0.30 / 0.15)  # 0.2 + (0.05 - 0.2) / 3


def test_family_rms_at_uses_the_lower_envelope():
    pts = [
        fronts.FrontPoint("a", 1.0, {"rms_acc": 0.2, "peak_rsd": 0.1}),
        fronts.FrontPoint("b", 2.0, {"rms_acc": 0.1, "peak_rsd": 0.3}),
        fronts.FrontPoint("c", 3.0, {"rms_acc": 0.15, "peak_rsd": 0.5}),  # worse and more travel: off the envelope
        fronts.FrontPoint("d", 4.0, {"rms_acc": 0.01, "peak_rsd": 0.2, "admissible": False}),  # failed
    ]
    front = fronts.Front("f", "family", points=pts)
    assert fronts.rms_at(front, 0.2) == pytest.approx(0.15)
    assert math.isnan(fronts.rms_at(front, 0.4))


def test_every_family_member_is_the_evaluation_of_its_controller():
    front = fronts.family_front("lqr", LQR, SHORT, episodes=2, seed=3, values=(100.0,))
    ref = evaluate_policy("x", lambda env: LQR.from_env(env, weights=RideWeights(acc=100.0)), SHORT, episodes=2, seed=3)
    (point,) = front.points
    assert point.knob == 100.0
    for key in ("rms_acc", "peak_rsd", "peak_rtf", "peak_acc"):
        assert point.summary[key] == ref.summary[key]
    assert point.summary["max_peak_rsd"] == max(r["peak_rsd"] for r in ref.episodes)
    assert point.admissible


def test_fronts_trade_comfort_for_travel():
    # More acceleration weight: a softer body and more suspension travel, for every family with a weight knob.
    for name in ("lqr", "pismc"):
        front = fronts.family_front(name, CONTROLLERS[name], SHORT, episodes=1, values=(3.0, 30.0, 300.0))
        rms = [p.rms for p in front.points]
        rsd = [p.rsd for p in front.points]
        assert rms[0] > rms[1] > rms[2], (name, rms)
        assert rsd[0] < rsd[1] < rsd[2], (name, rsd)
    # The skyhook's damping does the same over its useful range.
    sky = fronts.family_front("skyhook", CONTROLLERS["skyhook"], SHORT, episodes=1, values=(0.2, 1.0, 2.5))
    assert [p.rms for p in sky.points] == sorted((p.rms for p in sky.points), reverse=True)


def test_front_cli_writes_the_files_and_points(tmp_path, capsys):
    out = tmp_path / "fronts"
    code = evaluate.main(
        [
            "--front",
            "lqr,skyhook,lqr-sdre",
            "--front-values",
            "lqr=10,100",
            "--front-values",
            "skyhook=0.7",
            "--env-kwargs",
            json.dumps(SHORT),
            "--no-oracle",
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    assert code == 0

    def no_nan(constant: str) -> None:
        raise AssertionError(f"fronts.json holds {constant}: not strict JSON")

    doc = json.loads((out / "fronts.json").read_text(), parse_constant=no_nan)
    by_name = {f["name"]: f for f in doc["fronts"]}
    assert [p["knob"] for p in by_name["lqr"]["points"]] == [10.0, 100.0]
    assert [p["label"] for p in by_name["points"]["points"]] == ["passive", "lqr-sdre"]
    assert all(p["gap"] is None for f in doc["fronts"] for p in f["points"])  # no oracle: no gap (null)
    assert doc["road"] == "paper road"
    assert (out / "front.png").read_bytes()[:8] == PNG_MAGIC
    text = capsys.readouterr().out
    assert "lqr 100" in text and "skyhook 0.7" in text


@pytest.mark.parametrize(
    ("args", "text"),
    [
        (["--front", "nope"], "unknown policy 'nope'"),
        (["--front", "lqr", "--front-values", "lqr=a,b"], "must be numbers"),
        (["--front", "lqr", "--front-values", "lqr"], "FAMILY=V1,V2"),
        (["--front", "lqr", "--front-values", "pismc=1,2"], "not families in --front"),
        (["--front", "lqr", "--front-values", "lqr=-1"], "acc weight must be finite and >= 0"),
        (["--front", "skyhook", "--front-values", "skyhook=nan"], "finite numbers"),
        (["--front", "lqr", "--suite", "robustness"], "separate runs"),
    ],
)
def test_front_bad_input_is_one_clear_error_before_work(tmp_path, capsys, args, text):
    with pytest.raises(SystemExit):
        evaluate.main([*args, "--no-oracle", "--out", str(tmp_path / "o"), "--no-progress"])
    assert text in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_format_fronts_marks_inadmissible_points():
    ok = fronts.FrontPoint("good", 1.0, _summary(0.1, 0.3, 0.5, failure=0.0))
    bad = fronts.FrontPoint("bad", 2.0, _summary(0.05, 1.0, 1.2, failure=0.5))
    bad.summary["admissible"] = False
    text = fronts.format_fronts([fronts.Front("fam", "family", "k", [ok, bad])])
    assert "failed in 50% of episodes" in text
    assert "good" in text and text.count("✗") == 1


def _summary(rms, rsd, rtf, failure):
    return {
        "rms_acc": rms,
        "peak_acc": 3 * rms,
        "peak_rsd": rsd,
        "max_peak_rsd": rsd,
        "peak_rtf": rtf,
        "max_peak_rtf": rtf,
        "peak_force": 100.0,
        "failure_rate": failure,
        "admissible": failure == 0 and rsd < 1 and rtf < 1,
    }


def test_plot_fronts_draws_every_kind(tmp_path):
    fam = fronts.Front(
        "fam", "family", "k", [fronts.FrontPoint(f"p{i}", i, _summary(0.2 - i / 20, i / 5, 0.1, 0)) for i in range(3)]
    )
    pts = fronts.Front("points", "point", None, [fronts.FrontPoint("passive", None, _summary(0.25, 0.07, 0.05, 0))])
    oracle = _oracle(np.array([0.1, 0.2]), np.array([0.1, 0.05]))
    path = fronts.plot_fronts([fam, pts, oracle], tmp_path / "f.png", title="paper road")
    assert path.read_bytes()[:8] == PNG_MAGIC


def test_the_shipped_frontier_is_valid_for_this_code():
    # The paper road's frontier ships with the package for the gap column; it is keyed on the oracle's code, so a
    # change there needs `python benchmarks/oracle.py --part ship` (this test fails until then).
    from susp_gym import oracle

    for v in oracle.DEFAULT_FRONTIER_RSD:
        assert oracle.is_cached({}, v), f"no shipped oracle solution for max_rsd={v}"
        res = oracle.load_cached({}, v, oracle.DEFAULT_MAX_RTF)
        assert res is not None and res.from_cache, v
        if res.converged:
            assert res.metrics["peak_rsd"] <= v * (1 + oracle.CONSTRAINT_RTOL)


def test_no_causal_controller_beats_the_clairvoyant_oracle(tmp_path, capsys):
    # The gap column on the paper road at the defaults (the shipped frontier): >= 1 for every controller.
    code = evaluate.main(
        ["--policy", "passive,lqr,skyhook,pismc", "--out", str(tmp_path), "--no-figures", "--no-progress"]
    )
    assert code == 0
    out = capsys.readouterr().out
    assert "gap:" in out and "gap" in next(line for line in out.splitlines() if line.startswith("policy"))
    rows = {r["policy"]: r for r in json.loads((tmp_path / "metrics.json").read_text())}
    assert math.isfinite(rows["passive"]["gap"])  # passive's peak RSD, 0.070, lies inside the frontier
    for name, row in rows.items():
        assert 1.0 <= row["gap"] < 20.0, (name, row["gap"])
    assert "gap" in (tmp_path / "metrics.csv").read_text().splitlines()[0].split(",")


def test_front_needs_a_road_known_in_advance(tmp_path, capsys):
    with pytest.raises(SystemExit):
        evaluate.main(["--front", "lqr", "--road", "iso8608-C", "--out", str(tmp_path / "o"), "--no-progress"])
    assert "known in advance" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def _made_up_reference(tmp_path, roads):
    """A heldout.py --reference file, its front and its road: passive RMS 2.0 and a front of RMS 1 - peak RSD."""
    row = {"rms_acc": 1.0, "peak_acc": 1.0, "max_peak_acc": 1.0, "peak_rsd": 0.1, "max_peak_rsd": 0.1}
    row |= {"max_peak_rtf": 0.1, "rms_force_rate": 0.0, "failures": 0}
    # A made-up front: RMS 1.0 at peak RSD 0 falling to 0.0 at 1, so the model's front RMS is 1 - its peak RSD.
    front = [{"label": "f a", "peak_rsd": 0.0, "rms_acc": 1.0}, {"label": "f b", "peak_rsd": 1.0, "rms_acc": 0.0}]
    road = {"passive": {**row, "rms_acc": 2.0}, "classical": {}, "with_preview": {}, "fronts": {"f": front}}
    ref = tmp_path / "ref.json"
    ref.write_text(json.dumps({"episodes": 5, "preview_seconds": 0.0, "roads": dict.fromkeys(roads, road)}))
    return ref, front, road


def test_heldout_scores_against_the_reference_rows_it_is_given(tmp_path, benchmark_script, capsys):
    """benchmarks/heldout.py --reference: the model is scored, the passive and front rows are the file's."""
    heldout = benchmark_script("heldout")
    ref, front, road = _made_up_reference(tmp_path, heldout.ROADS)
    out = tmp_path / "out.json"
    assert heldout.main(["ppo-residual", "--episodes", "5", "--reference", str(ref), "--out", str(out)]) == 0
    for r in json.loads(out.read_text())["roads"].values():
        m = r["models"]["ppo-residual"]
        assert m["vs_passive"] == pytest.approx(m["rms_acc"] / 2.0 - 1.0)
        assert m["front_rms"] == pytest.approx(1.0 - m["peak_rsd"])
        # The episodes whose tire lifted: some exactly when the worst episode's peak |RTF| reaches 1.
        assert 0 <= m["tire_lifted"] <= 5 and (m["tire_lifted"] > 0) == (m["max_peak_rtf"] >= 1.0)
        assert m["peak_rtf"] <= m["max_peak_rtf"]
        assert r["fronts"] == {"f": front}
    assert "(!)" not in capsys.readouterr().out  # no episode ended early: no row is marked
    # --agent-env-kwargs: the model's episodes get them, the reference rows stay the file's.
    out2 = tmp_path / "out2.json"
    argv = ["ppo-residual", "--episodes", "5", "--reference", str(ref), "--out", str(out2)]
    assert heldout.main([*argv, "--agent-env-kwargs", '{"noise": false}']) == 0
    quiet = json.loads(out2.read_text())
    assert quiet["agent_env_kwargs"] == {"noise": False}
    for name, r in quiet["roads"].items():
        noisy = json.loads(out.read_text())["roads"][name]
        assert r["models"]["ppo-residual"]["rms_acc"] != noisy["models"]["ppo-residual"]["rms_acc"]
        assert r["passive"] == noisy["passive"] and r["fronts"] == noisy["fronts"]
    for bad, match in (('{"road": "bump"}', "must not set"), ('{"filter": "nope"}', "--agent-env-kwargs")):
        with pytest.raises(ValueError, match=match):
            heldout.parse_agent_env_kwargs(bad)
    capsys.readouterr()
    # A model whose observation the roads do not give (ppo-preview without --preview-seconds) is refused before
    # any episode runs; a road-free model gets its filter without being told.
    with pytest.raises(SystemExit):
        heldout.main(["ppo-preview", "--episodes", "5", "--reference", str(ref), "--out", str(tmp_path / "x.json")])
    assert "ppo-preview observes a 0.5 s road preview" in capsys.readouterr().err
    assert not (tmp_path / "x.json").exists()
    from agents import load_agent

    assert heldout.model_env_kwargs(load_agent("ppo-preview-tire"), {"road": "paper"}) == {
        "filter": "road_free",
        "road": "paper",
    }
    # A row whose episodes ended early is marked, and the table says its means include them.
    failed = {**road, "passive": {**road["passive"], "failures": 1}}
    ref.write_text(json.dumps({"episodes": 5, "preview_seconds": 0.0, "roads": dict.fromkeys(heldout.ROADS, failed)}))
    assert heldout.main(["ppo-residual", "--episodes", "5", "--reference", str(ref)]) == 0
    printed = capsys.readouterr().out
    assert "| passive | 2.0000 (!) |" in printed and "the means include them" in printed
    ref.write_text(json.dumps({"episodes": 20, "preview_seconds": 0.0, "roads": {}}))
    with pytest.raises(SystemExit, match="scored with episodes 20"):
        heldout.main(["ppo-residual", "--episodes", "5", "--reference", str(ref)])
    # --road: other scoring roads, labelled as the protocol's; the reference must hold them.
    assert heldout.parse_roads(['{"road": "iso8608-C", "speed": 20}']) == {
        "iso8608-C 20 m/s": {"road": "iso8608-C", "speed": 20}
    }
    assert list(heldout.parse_roads(['{"road": "bump", "road_options": {"height": 0.1}}'])) == [
        'bump {"road_options": {"height": 0.1}}'
    ]
    with pytest.raises(ValueError, match="--road"):
        heldout.parse_roads(['{"road": "nosuch"}'])
    with pytest.raises(ValueError, match="--preview-seconds"):
        heldout.parse_roads(['{"preview_seconds": 0.5}'])
    ref.write_text(json.dumps({"episodes": 5, "preview_seconds": 0.0, "roads": dict.fromkeys(heldout.ROADS, road)}))
    with pytest.raises(SystemExit, match="no rows for road"):
        heldout.main(["ppo-residual", "--episodes", "5", "--reference", str(ref), "--road", '{"road": "iso8608-B"}'])


def test_heldout_names_the_checkpoint_a_trials_best_model_holds(tmp_path, benchmark_script):
    """--sweep rows say at how many steps the trial's best model was saved (train.py's selection_key)."""
    heldout = benchmark_script("heldout")
    run = tmp_path / "runs" / "ppo-c00-s0"
    run.mkdir(parents=True)
    rows = [
        {"timesteps": 0, "failure_rate": 0.0, "outside_limits": 0, "rms_acc_completed": 0.9, "rms_acc": 0.9},
        {"timesteps": 25000, "failure_rate": 0.0, "outside_limits": 0, "rms_acc_completed": 0.5, "rms_acc": 0.5},
        # Lower RMS, but an episode ended early: ending early ranks first.
        {"timesteps": 50000, "failure_rate": 0.1, "outside_limits": 0, "rms_acc_completed": 0.4, "rms_acc": 0.4},
    ]
    (run / "evaluations.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    assert heldout.selected_at(run) == 25000
    assert heldout.selected_at(tmp_path / "runs" / "missing") is None


def test_heldout_sweep_rows_record_the_selected_checkpoint(tmp_path, benchmark_script, capsys):
    """heldout.py --sweep: each trial's row and JSON say at how many steps its best model was saved."""
    import shutil

    heldout = benchmark_script("heldout")
    run = tmp_path / "sweep" / "runs" / "ppo-c00-s0"
    run.mkdir(parents=True)
    shutil.copy(TRAINED_DIR / "ppo-residual.zip", run / "best_model.zip")
    rows = [
        {"timesteps": 0, "failure_rate": 0.0, "outside_limits": 0, "rms_acc_completed": 0.9},
        {"timesteps": 75000, "failure_rate": 0.0, "outside_limits": 0, "rms_acc_completed": 0.5},
    ]
    (run / "evaluations.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    ref, _, _ = _made_up_reference(tmp_path, heldout.ROADS)
    out = tmp_path / "out.json"
    argv = ["--sweep", str(tmp_path / "sweep"), "--episodes", "5", "--reference", str(ref), "--out", str(out)]
    assert heldout.main(argv) == 0
    assert "| ppo-c00-s0 (best at 75k) |" in capsys.readouterr().out
    for r in json.loads(out.read_text())["roads"].values():
        assert r["models"]["ppo-c00-s0"]["selected_at_timesteps"] == 75000
