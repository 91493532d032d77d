"""The per-seed LPAC table's arithmetic (:mod:`training.lpac_table`): the summary's mean, std
and seed counts, the printed table, and the merge of several runs' JSON (the concatenation
of their seed ranges; another policy's column swapped in)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from baselines._cli import BadArguments
from training import lpac_table
from training.lpac_table import merge, print_table, summarise


def _rows(seeds, rng):
    return [
        {
            "seed": s,
            "lpac": float(rng.uniform(0.2, 0.6)),
            "clairvoyant": float(rng.uniform(0.1, 0.3)),
            "centralized_cvt": float(rng.uniform(0.3, 0.7)),
        }
        for s in seeds
    ]


def _write(path, rows):
    path.write_text(json.dumps({"args": {}, "rows": rows, "summary": {}}))
    return str(path)


def test_summarise_is_mean_std_and_the_seeds_the_policy_ends_below():
    rows = [
        {"seed": 0, "lpac": 0.3, "cvt": 0.5},
        {"seed": 1, "lpac": 0.6, "cvt": 0.4},
        {"seed": 2, "lpac": 0.2, "cvt": 0.25},
        {"seed": 3, "lpac": 0.4},  # cvt not run on this seed
    ]
    s = summarise(rows, ["lpac", "cvt"], {"lpac": 1.5})
    assert s["cvt"]["mean"] == pytest.approx(np.mean([0.5, 0.4, 0.25]), rel=1e-15)
    assert s["cvt"]["std"] == pytest.approx(np.std([0.5, 0.4, 0.25]), rel=1e-15)  # population
    assert (s["cvt"]["policy_below_on"], s["cvt"]["seeds"]) == (2, 3)
    assert s["lpac"]["mean"] == pytest.approx(np.mean([0.3, 0.6, 0.2, 0.4]), rel=1e-15)
    assert (s["lpac"]["policy_below_on"], s["lpac"]["seeds"]) == (0, 4)  # never below itself
    assert s["lpac"]["s_per_episode"] == 1.5 and np.isnan(s["cvt"]["s_per_episode"])


def test_print_table_prints_one_markdown_row_per_controller(capsys):
    rows = [{"seed": 0, "lpac": 0.3, "cvt": 0.5}, {"seed": 1, "lpac": 0.5, "cvt": 0.4}]
    print_table(summarise(rows, ["lpac", "cvt"], {"lpac": 2.0, "cvt": 0.5}), 2)
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("| controller | normalized cost (mean +- std) |")
    assert lines[2] == "| lpac | 0.400 +- 0.100 | 0 / 2 | 2.0 |"
    assert lines[3] == "| cvt | 0.450 +- 0.050 | 1 / 2 | 0.5 |"
    assert len(lines) == 4


def test_merge_of_two_seed_ranges_equals_the_table_of_their_concatenation(tmp_path, capsys):
    rng = np.random.default_rng(0)
    a, b = _rows(range(5, 10), rng), _rows(range(0, 5), rng)
    got = merge([_write(tmp_path / "a.json", a), _write(tmp_path / "b.json", b)])
    both = sorted(a + b, key=lambda r: r["seed"])
    assert got["rows"] == both
    names = ["lpac", "clairvoyant", "centralized_cvt"]
    want = summarise(both, names, {})
    assert got["summary"].keys() == want.keys()
    for n in names:
        for k in ("mean", "std", "policy_below_on", "seeds"):
            assert got["summary"][n][k] == want[n][k]
    assert "| centralized_cvt |" in capsys.readouterr().out


def test_merge_joins_the_columns_of_one_seed_and_takes_the_policy_column_from_another_run(
    tmp_path, capsys
):
    base = [
        {"seed": 0, "lpac": 0.5, "clairvoyant": 0.2},
        {"seed": 1, "lpac": 0.6, "clairvoyant": 0.1},
    ]
    extra = [{"seed": 1, "decentralized_cvt": 0.7}]  # another column for seed 1
    other = [{"seed": 0, "lpac": 0.15}, {"seed": 1, "lpac": 0.05}, {"seed": 9, "lpac": 0.0}]
    got = merge(
        [_write(tmp_path / "a.json", base), _write(tmp_path / "b.json", extra)],
        _write(tmp_path / "p.json", other),
    )
    assert got["rows"] == [
        {"seed": 0, "lpac": 0.15, "clairvoyant": 0.2},
        {"seed": 1, "lpac": 0.05, "clairvoyant": 0.1, "decentralized_cvt": 0.7},
    ]  # seed 9 is in no run: not added
    assert got["summary"]["clairvoyant"]["policy_below_on"] == 2
    assert got["summary"]["decentralized_cvt"]["seeds"] == 1


def test_main_merge_reads_the_files_and_refuses_a_bad_argument_count(tmp_path, capsys):
    rng = np.random.default_rng(1)
    a = _write(tmp_path / "a.json", _rows(range(3), rng))
    b = _write(tmp_path / "b.json", _rows(range(3, 6), rng))
    assert [r["seed"] for r in lpac_table.main(["merge", f"{a},{b}"])["rows"]] == list(range(6))
    with pytest.raises(BadArguments) as e:
        lpac_table.main(["merge"])
    assert e.value.code == 2
    assert "usage: python -m training.lpac_table merge" in capsys.readouterr().err
