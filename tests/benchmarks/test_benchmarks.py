"""Every benchmark script runs in its smallest configuration and prints its table: the header
of its columns, one row per case with finite positive times, and its ratio column (measured
over its floor or reference in the same run) where it has one. The numbers themselves are
not checked (they depend on the machine); runs over ~10 s are marked slow."""

from __future__ import annotations

import importlib
import re

import pytest

NUMBER = r"[0-9]+(?:\.[0-9]+)?(?:e[+-]?[0-9]+)?"


def _run(module: str, argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    mod = importlib.import_module(f"benchmarks.{module}")
    mod.main(argv)
    return capsys.readouterr().out


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def _positive(text: str) -> float:
    m = re.match(NUMBER, text.strip())
    assert m, text
    v = float(m.group(0))
    assert v > 0, text
    return v


def test_env(capsys):
    out = _run("env", ["--steps", "20", "--repeats", "1", "--n", "4", "--no-render"], capsys)
    lines = out.splitlines()
    head = next(i for i, ln in enumerate(lines) if ln.startswith("| n |"))
    assert _cells(lines[head])[:3] == ["n", "parallel step", "array core"]
    row = _cells(lines[head + 2])
    assert row[0] == "4" and all(_positive(c) for c in row[1:])


def test_geometry(capsys):
    argv = ["--repeats", "2", "--no-reference", "--no-accuracy", "--no-compile"]
    lines = _run("geometry", argv, capsys).splitlines()
    assert lines[0].split() == ["density", "n", "fast", "shapely", "reference", "delaunay"]
    rows = [ln.split() for ln in lines[2:] if ln.split() and ln.split()[0] == "uniform"]
    assert [r[1] for r in rows] == ["4", "16", "64", "256", "1024"]
    for r in rows:
        _positive(r[2])  # fast: value and unit
        assert r[3] in ("us", "ms", "s")


def test_geometry3d_has_the_ratio_over_delaunay(capsys):
    lines = _run("geometry3d", ["--rounds", "1"], capsys).splitlines()
    assert "/ Delaunay" in lines[1]
    ratios = {ln[:36].strip(): ln.split()[-1] for ln in lines[2:] if ln.endswith("x")}
    assert ratios["scipy Delaunay"] == "1.00x"  # the floor over itself
    assert _positive(ratios["partition"].rstrip("x")) > 0


def test_lpac(capsys):
    argv = ["--scenario", "lpac-small", "--steps", "5", "--repeats", "1"]
    lines = _run("lpac", argv, capsys).splitlines()
    head = next(i for i, ln in enumerate(lines) if ln.startswith("| baseline |"))
    assert _cells(lines[head])[:4] == ["baseline", "controller", "env.step", "both"]
    rows = {_cells(ln)[0]: _cells(ln) for ln in lines[head + 2 : head + 5]}
    assert set(rows) == {"clairvoyant", "centralized_cvt", "decentralized_cvt"}
    for r in rows.values():
        c, s, both = (_positive(x) for x in r[1:4])
        assert both == pytest.approx(c + s, abs=0.011)  # both = controller + env.step


def test_lpac_policy(capsys):
    pytest.importorskip("torch")
    lines = _run("lpac_policy", ["--repeats", "1"], capsys).splitlines()
    assert _cells(lines[0]) == ["case", "ms per call", "us per agent"]
    rows = [_cells(ln) for ln in lines[2:] if ln.startswith("|")]
    assert any(r[0].startswith("policy forward") for r in rows)
    for r in rows:
        assert _positive(r[1]) and _positive(r[2])


def test_memory_reports_the_growth(capsys):
    argv = ["--steps", "200", "--n", "4", "--num-envs", "2"]
    out = _run("memory", argv, capsys)
    growth = re.findall(r"growth ([+-]" + NUMBER + r") MB", out)
    assert len(growth) == 2  # the parallel env and the VectorCoverageEnv
    assert "RSS (MB)" in out


def test_mpe_prints_the_ratio_column_or_says_why_not(capsys):
    lines = _run("mpe", ["--rounds", "1", "--steps", "20"], capsys).splitlines()
    assert lines[0].split()[-1] == "ratio"
    assert _positive(lines[1].split()[1])  # coverage us/step
    try:
        import mpe2  # noqa: F401
    except ImportError:
        assert "mpe2 is not installed" in lines[-1]
    else:
        assert re.search(r"median ratio", lines[-1])


def test_scale_has_the_ratio_over_the_floor(capsys):
    lines = _run("scale", ["--n", "16", "--repeats", "1"], capsys).splitlines()
    assert "vs floor" in lines[1]
    row = lines[2].split()
    ratio = [c for c in row if c.endswith("x")]
    assert row[0] == "16" and len(ratio) == 1 and _positive(ratio[0].rstrip("x"))
    # the ratio is the parallel step over the Delaunay floor (columns 1 and 3)
    want = float(row[1]) / float(row[3])
    assert float(ratio[0].rstrip("x")) == pytest.approx(want, rel=0.02, abs=0.06)  # rounded


def test_accuracy(capsys):
    lines = _run("accuracy", ["--configs", "1", "--only", "paper-fig1"], capsys).splitlines()
    assert lines[0].split()[:4] == ["density", "n", "cfg", "mass"]
    rows = [ln for ln in lines if ln.startswith("paper-fig1 Gaussian")]
    assert [ln[26:30].strip() for ln in rows] == ["4", "16", "64"]


def test_gauss_moments_prints_its_ratios(capsys):
    out = _run("gauss_moments", ["--quick", "--goals", "--rounds", "1"], capsys)
    assert "| partition n=16 Gaussian, tol 1e-6 |" in out
    for name in ("Gaussian partition / Delaunay", "batched Gaussian / uniform"):
        m = re.search(re.escape(name) + r": median (" + NUMBER + ")", out)
        assert m and float(m.group(1)) > 0


@pytest.mark.slow
def test_vector(capsys):
    argv = ["--batches", "1", "--repeats", "1", "--min-time", "0.01"]
    lines = _run("vector", argv, capsys).splitlines()
    assert lines[1].split()[:4] == ["density", "B", "1", "thread"]
    rows = [ln.split() for ln in lines[3:] if ln.split()]
    assert {r[0] for r in rows} >= {"gaussian", "uniform"}
    for r in rows:
        assert r[1] == "1" and _positive(r[2]) and r[5].endswith("%")


@pytest.mark.slow
def test_partition_compare_of_a_tree_with_itself_has_ratio_one(capsys):
    argv = ["--tree", "new=.", "--rounds", "1", "--scale", "0.01"]
    lines = _run("partition_compare", argv, capsys).splitlines()
    assert _cells(lines[0])[:3] == ["case", "new (us)", "new / new"]
    rows = [_cells(ln) for ln in lines[2:] if ln.startswith("| n=")]
    assert len(rows) == 4 and all(r[2] == "1.000" for r in rows)


@pytest.mark.slow
def test_the_suite_quick(capsys):
    out = _run("__main__", ["--quick"], capsys)
    head = next(ln for ln in out.splitlines() if "floor / reference (same run)" in ln)
    assert _cells(head)[-1] == "ratio"
