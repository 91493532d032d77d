"""baselines.evaluate where a metric is undefined: no H* on scenarios that draw a new
density every episode (lpac), no exploration under full knowledge."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from baselines.evaluate import evaluate, format_table, main, write_outputs


def _strict(path: Path) -> dict:
    def bare(c: str) -> None:
        pytest.fail(f"bare {c} in {path}")

    return json.loads(path.read_text(), parse_constant=bare)


@pytest.fixture(scope="module")
def lpac_eval():
    return evaluate(
        "lpac-small", "clairvoyant,random", n_agents=3, seeds=2, max_cycles=3, progress=False
    )


def test_lpac_table_says_na_not_nan(lpac_eval) -> None:
    table = format_table(lpac_eval)
    assert "nan" not in table.lower()
    assert "H* = n/a" in table
    assert "gap to H*" not in table  # undefined for every controller: left out
    assert "normalized cost" in table and "explored" in table


def test_lpac_json_holds_null_not_nan(lpac_eval, tmp_path: Path) -> None:
    paths = write_outputs(lpac_eval, tmp_path)
    doc = _strict(paths["json"])
    assert doc["optimal_cost"] is None
    assert all(r["gap_pct"] is None for r in doc["runs"])
    assert all(s["gap_pct_mean"] is None for s in doc["summary"])
    assert all(0 < r["exploration_ratio"] <= 1 for r in doc["runs"])  # defined ones stay numbers


def test_full_knowledge_json_has_null_exploration(tmp_path: Path, capsys) -> None:
    out = tmp_path / "o"
    argv = ["--scenario", "uniform", "--controllers", "lloyd", "--n-agents", "3", "--seeds", "1"]
    argv += ["--max-cycles", "3", "--optimal-starts", "1", "--no-progress", "--out", str(out)]
    assert main(argv) == 0
    doc = _strict(out / "uniform__n3.json")
    assert doc["optimal_cost"] > 0
    assert doc["runs"][0]["exploration_ratio"] is None
    assert "nan" not in capsys.readouterr().out.lower()


def test_default_out_value(capsys) -> None:
    from baselines import evaluate as mod

    with pytest.raises(SystemExit):
        mod.main(["--help"])
    assert "(default: results/baselines)" in " ".join(capsys.readouterr().out.split())
