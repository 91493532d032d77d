"""The evaluation, demo and figure commands on tiny budgets."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from baselines import evaluate as ev_mod
from baselines import figures
from baselines.demo import main as demo_main


def test_evaluate__scores_every_controller_on_the_same_seeds():
    ev = ev_mod.evaluate(
        "paper-fig1",
        "lloyd,zero",
        n_agents=4,
        seeds=2,
        max_cycles=15,
        progress=False,
        optimal_starts=2,
    )
    assert [r.controller for r in ev.runs] == ["lloyd", "lloyd", "zero", "zero"]
    assert [r.seed for r in ev.runs] == [0, 1, 0, 1]
    lloyd, zero = ev.summary()
    # same seeds, same start: the zero controller keeps the initial cost
    assert zero["final_cost_mean"] > lloyd["final_cost_mean"]
    assert zero["control_effort_mean"] == 0.0 and zero["steps_to_1pct_mean"] == 0.0
    assert np.isfinite(ev.optimal_cost) and lloyd["gap_pct_mean"] > 0
    assert ev.cost_curves["lloyd"].shape == (2, 16)
    table = ev_mod.format_table(ev)
    assert "lloyd" in table and "zero" in table and "gap to H*" in table


def test_evaluate__cli_writes_csv_json_and_png(tmp_path, capsys):
    code = ev_mod.main(
        [
            "--scenario", "uniform", "--controllers", "lloyd,pcenter,random", "--n-agents", "4",
            "--seeds", "2", "--max-cycles", "10", "--out", str(tmp_path), "--no-progress",
            "--optimal-starts", "2",
        ]
    )  # fmt: skip
    assert code == 0
    out = capsys.readouterr().out
    assert "pcenter" in out and "H* =" in out
    rows = list(csv.DictReader(open(tmp_path / "uniform__n4.csv")))
    assert len(rows) == 6 and {r["controller"] for r in rows} == {"lloyd", "pcenter", "random"}
    doc = json.load(open(tmp_path / "uniform__n4.json"))
    assert doc["n_agents"] == 4 and len(doc["summary"]) == 3 and doc["optimal_cost"] > 0
    assert (tmp_path / "uniform__n4.png").stat().st_size > 10_000


def test_evaluate__unicycle_and_pd_run_with_their_own_dynamics():
    ev = ev_mod.evaluate(
        "paper-fig1",
        ["pd", "unicycle"],
        n_agents=3,
        seeds=1,
        max_cycles=5,
        optimal=False,
        progress=False,
    )
    assert [r.dynamics for r in ev.runs] == ["double_integrator", "unicycle"]
    assert np.isnan(ev.optimal_cost) and np.isnan(ev.runs[0].gap_pct)


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"controllers": "lloyd,nope"}, "nope"),
        ({"controllers": ""}, "no controllers"),
        ({"seeds": 0}, "seeds"),
        ({"scenario": "fig9"}, "fig9"),
        ({"controllers": "pd", "dynamics": "unicycle"}, "unicycle"),
    ],
)
def test_evaluate__rejects_bad_arguments(kw, match):
    args = {"scenario": "paper-fig1", "controllers": "lloyd", "seeds": 1, "progress": False}
    args.update(kw)
    with pytest.raises(ValueError, match=match):
        ev_mod.evaluate(**args)


def test_evaluate__cli_reports_bad_input_with_exit_code_2(capsys):
    assert ev_mod.main(["--controllers", "lloid", "--no-progress"]) == 2
    assert "lloid" in capsys.readouterr().err


def test_demo__prints_the_cost_table_and_writes_the_picture(tmp_path, capsys):
    assert demo_main(["--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "H_V,1" in out and "H*" in out
    assert (tmp_path / "lloyd_paper-fig1.png").stat().st_size > 20_000


def test_figures__line_formation_and_tracking_pictures(tmp_path):
    for key in ("line", "tracking"):
        path, r = figures.make_figure(key, tmp_path)
        assert path.exists() and path.stat().st_size > 20_000
        assert r.final_cost < r.cost[0]
    with pytest.raises(ValueError, match="fig9"):
        figures.make_figure("fig9", tmp_path)


def test_figures__partial_knowledge_episode(tmp_path):
    path, r = figures.make_figure("lpac", tmp_path)
    assert path.name == "lpac_decentralized_cvt.png" and path.stat().st_size > 20_000
    assert r.steps == 300


@pytest.mark.parametrize("command", ["evaluate", "demo", "figures"])
def test_cli__unwritable_out_is_reported_before_any_work(tmp_path, capsys, command):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    out = str(blocker / "results")
    main = {"evaluate": ev_mod.main, "demo": demo_main, "figures": figures.main}[command]
    assert main(["--out", out]) == 2
    err = capsys.readouterr()
    assert "--out" in err.err and "is a file" in err.err
    assert err.out == ""  # nothing ran
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]


def test_demo__bad_scenario_is_reported_with_exit_code_2(tmp_path, capsys):
    assert demo_main(["--scenario", "nope", "--out", str(tmp_path / "d")]) == 2
    assert "nope" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()
