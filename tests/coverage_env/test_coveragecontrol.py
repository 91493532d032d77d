"""CoverageControl interoperability (coverage_env.coveragecontrol): IDF and positions files,
polygon features, the sum density, and the side-by-side benchmark's fallback."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from coverage_env.coveragecontrol import (
    DensitySum,
    UniformPolygons,
    polygon_moments,
    read_idf,
    read_instance,
    read_positions,
    write_idf,
    write_positions,
)
from coverage_env.densities import KIND_NORMAL_FEATURES, NormalFeatures
from coverage_env.domain import ConvexPolygon
from coverage_env.geometry import partition
from coverage_env.scenarios import NormalFeatureDraw

ENV_DEFAULTS = {"scenario": "lpac"}

# CoverageControl's WriteDistributions layout: the keyword on a line of its own
CC_LAYOUT = """CircularBND
100.5 200.25 40 8
BND
500 600 30 50 0.25 6
Uniform
4 0.002
0 0
300 0
300 300
0 300
"""
POINTS = np.random.default_rng(0).uniform(0, 1024, (400, 2))
SQUARE = np.array([[0.0, 0.0], [300.0, 0.0], [300.0, 300.0], [0.0, 300.0]])


def _write(tmp_path, text, name="f.env"):
    p = tmp_path / name
    p.write_text(text)
    return p


def _reference() -> tuple[NormalFeatures, UniformPolygons]:
    nf = NormalFeatures(
        [[100.5, 200.25], [500, 600]], [[40, 40, 0], [30, 50, 0.25]], [8, 6], truncation=2.0
    )
    return nf, UniformPolygons([SQUARE], [0.002])


def test_coveragecontrols_layout_reads_as_the_features_it_names(tmp_path):
    d = read_idf(_write(tmp_path, CC_LAYOUT))
    assert isinstance(d, DensitySum)
    nf, up = _reference()
    got_nf, got_up = d.terms
    np.testing.assert_array_equal(got_nf.means, nf.means)
    np.testing.assert_array_equal(got_nf.covariances, nf.covariances)
    np.testing.assert_array_equal(got_nf.scales, nf.scales)
    assert got_nf.truncation == 2.0
    np.testing.assert_array_equal(got_nf(POINTS), nf(POINTS))
    np.testing.assert_array_equal(d(POINTS), nf(POINTS) + up(POINTS))
    assert d.compiled_form() is None  # a polygon term: no exact closed form


def test_layout_comments_and_blank_lines_do_not_matter(tmp_path):
    text = (
        "# two features\n\nCircularBND 100.5 200.25 40 8   # the first\n"
        "BND 500 600\n  30 50 0.25 6\n\nUniform 4 0.002 0 0 300 0 300 300 0 300\n"
    )
    a = read_idf(_write(tmp_path, text, "a.env"))
    b = read_idf(_write(tmp_path, CC_LAYOUT, "b.env"))
    np.testing.assert_array_equal(a(POINTS), b(POINTS))


def test_normal_features_only_give_normal_features_with_its_compiled_form(tmp_path):
    d = read_idf(_write(tmp_path, "CircularBND 10 20 40 8\nCircularBND 300 300 55 6.5\n"))
    assert type(d) is NormalFeatures
    ref = NormalFeatures([[10, 20], [300, 300]], [40, 55], [8, 6.5])
    kind, rows = d.compiled_form()
    assert kind == KIND_NORMAL_FEATURES
    np.testing.assert_array_equal(rows, ref.compiled_form()[1])
    # the mass of a feature is its scale (CoverageControl's normalised pdf times scale)
    assert d.feature_masses()[0] == pytest.approx(8 * (1 - math.exp(-2)))


def test_truncation_is_the_readers_parameter(tmp_path):
    f = _write(tmp_path, "CircularBND 0 0 10 1\n")
    q = np.array([[25.0, 0.0]])  # 2.5 sigma
    assert read_idf(f)(q)[0] == 0.0
    assert read_idf(f, truncation=None)(q)[0] == pytest.approx(
        math.exp(-(2.5**2) / 2) / (2 * math.pi * 100)
    )


def test_bnd_as_coveragecontrol_computes_it(tmp_path):
    f = _write(tmp_path, "BND 0 0 30 50 0.5 6\n")
    cc = read_idf(f, bnd="coveragecontrol")
    np.testing.assert_array_equal(cc.covariances[0], np.eye(2) * 900.0)
    declared = read_idf(f)
    assert declared.covariances[0, 0, 1] == pytest.approx(0.5 * 30 * 50)
    with pytest.raises(ValueError, match="bnd must be"):
        read_idf(f, bnd="cpu")  # type: ignore[arg-type]


def test_uniform_polygons_only_and_resolution(tmp_path):
    f = _write(tmp_path, "Uniform 3 0.5 0 0 10 0 0 10\n")
    d = read_idf(f)
    assert type(d) is UniformPolygons
    assert d(np.array([[1.0, 1.0], [9.0, 9.0]])).tolist() == [0.5, 0.0]
    assert read_idf(f, resolution=0.5)(np.array([[1.0, 1.0]]))[0] == 2.0
    assert d.mass() == pytest.approx(25.0)


def test_overlapping_polygons_take_the_largest_importance_and_moments_are_exact():
    a = SQUARE
    b = SQUARE + 150.0
    u = UniformPolygons([a, b], [1.0, 3.0])
    q = np.array([[100.0, 100.0], [200.0, 200.0], [400.0, 400.0], [500.0, 500.0]])
    assert u(q).tolist() == [1.0, 3.0, 3.0, 0.0]
    # mass: 3 on b, 1 on a minus the overlap (150 x 150)
    assert u.mass() == pytest.approx(3 * 300**2 + 300**2 - 150**2)
    # a region over a alone: the closed forms of a uniform square
    m, s, j = u.moments([[0, 0], [100, 0], [100, 100], [0, 100]], about=(0.0, 0.0))
    assert m == pytest.approx(1e4)
    np.testing.assert_allclose(s, [5e5, 5e5])
    assert j == pytest.approx(2 * 100**4 / 3)


def test_non_convex_polygon():
    ell = np.array([[0, 0], [20, 0], [20, 10], [10, 10], [10, 20], [0, 20]], dtype=float)
    u = UniformPolygons([ell], [2.0])
    assert u(np.array([[5.0, 15.0], [15.0, 15.0], [15.0, 5.0]])).tolist() == [2.0, 0.0, 2.0]
    assert u.mass() == pytest.approx(2 * 300.0)
    a, s, _ = polygon_moments(ell[::-1])  # clockwise: the counter-clockwise result
    assert a == pytest.approx(300.0)
    np.testing.assert_allclose(s / a, [25 / 3, 25 / 3])


def test_round_trip_is_exact(tmp_path):
    d = read_idf(_write(tmp_path, CC_LAYOUT))
    out = write_idf(tmp_path / "out.env", d)
    back = read_idf(out)
    for t0, t1 in zip(d.terms, back.terms):
        np.testing.assert_array_equal(t0(POINTS), t1(POINTS))
    np.testing.assert_array_equal(back.terms[0].means, d.terms[0].means)
    np.testing.assert_array_equal(back.terms[1].polygons[0], SQUARE)
    assert out.read_text().splitlines()[:2] == ["CircularBND", "100.5 200.25 40 8"]
    # a scenario's draw: random floats round trip bit for bit
    nf = NormalFeatureDraw()(np.random.default_rng(5))
    back = read_idf(write_idf(tmp_path / "draw.env", nf))
    np.testing.assert_array_equal(back.means, nf.means)
    np.testing.assert_array_equal(back.covariances, nf.covariances)
    np.testing.assert_array_equal(back.scales, nf.scales)
    np.testing.assert_array_equal(back(POINTS), nf(POINTS))


def test_positions_round_trip_and_instance(tmp_path):
    pos = np.random.default_rng(1).uniform(0, 1024, (32, 2))
    f = write_positions(tmp_path / "0.pos", pos)
    np.testing.assert_array_equal(read_positions(f), pos)
    np.testing.assert_array_equal(read_positions(f, n_agents=32), pos)
    write_idf(tmp_path / "0.env", NormalFeatureDraw()(np.random.default_rng(2)))
    kw = read_instance(tmp_path / "0.env", f)
    assert kw["n_agents"] == 32
    np.testing.assert_array_equal(kw["initial_positions"], pos)


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        ("CircularBND 1 2 40 8\nGaussian 1 2 3\n", r"line 2: unknown feature type 'Gaussian'"),
        ("CircularBND 1 2\n40 abc\n", r"line 2: 'abc' is not a number \(scale of CircularBND\)"),
        (
            "\nBND 1 2 3 4 0.5\n",
            r"line 2: the file ends inside BND \(from line 2\): scale is missing",
        ),
        ("CircularBND 1 2 -4 8\n", r"line 1: sigma of CircularBND must be > 0, got -4.0"),
        ("BND 1 2 3 4\n1.5 6\n", r"line 2: rho of BND must lie in \(-1, 1\), got 1.5"),
        ("CircularBND 1 2 4 0\n", r"line 1: scale of CircularBND must be > 0"),
        ("CircularBND 1 nan 4 1\n", r"line 1: 'nan' is not finite \(y of CircularBND\)"),
        ("Uniform 3.5 1 0 0 1 0 0 1\n", r"line 1: '3.5' is not a vertex count"),
        ("Uniform\n2 1 0 0 1 0\n", r"line 2: a Uniform polygon needs at least 3 vertices, got '2'"),
        ("Uniform 3 -1 0 0 1 0 0 1\n", r"line 1: importance of Uniform must be >= 0, got -1.0"),
        (
            "Uniform 4 1\n0 0\n1 1\n1 0\n0 1\n",
            r"line 1: the Uniform polygon is not a simple polygon",
        ),
        ("Uniform 4 1 0 0 1 0\n", r"line 1: the file ends inside Uniform \(from line 1\): x3"),
        ("# nothing\n\n", r"no feature"),
    ],
)
def test_idf_errors_name_file_line_and_token(tmp_path, text, pattern):
    f = _write(tmp_path, text)
    with pytest.raises(ValueError, match=re.escape(str(f)) + ".*" + pattern):
        read_idf(f)


def test_unreadable_files(tmp_path):
    with pytest.raises(ValueError, match="cannot read"):
        read_idf(tmp_path / "missing.env")
    (tmp_path / "bin.env").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ValueError, match="not a text file"):
        read_idf(tmp_path / "bin.env")


@pytest.mark.parametrize(
    ("text", "pattern", "n"),
    [
        ("1 2\n3 x\n", r"line 2: 'x' is not a number \(y of robot 1\)", None),
        ("1 2\n3\n", r"line 2: robot 1 has an x but no y", None),
        ("# none\n", r"no position", None),
        ("1 2\n3 4\n", r"2 positions, expected 3", 3),
        ("1 inf\n", r"line 1: 'inf' is not finite", None),
    ],
)
def test_positions_errors(tmp_path, text, pattern, n):
    f = _write(tmp_path, text, "p.pos")
    with pytest.raises(ValueError, match=re.escape(str(f)) + ".*" + pattern):
        read_positions(f, n_agents=n)


def test_writer_refuses_what_the_format_cannot_hold(tmp_path):
    from coverage_env.densities import Gaussian

    with pytest.raises(ValueError, match="write_idf writes"):
        write_idf(tmp_path / "g.env", Gaussian())
    with pytest.raises(ValueError, match="finite"):
        write_positions(tmp_path / "p.pos", [[0.0, np.nan]])


def test_sum_of_compiled_terms_concatenates_exactly():
    a = NormalFeatures([[100, 100]], [40], [8])
    b = NormalFeatures([[300, 500], [700, 200]], [50, 45], [6, 9])
    s = DensitySum([a, b])
    kind, rows = s.compiled_form()
    assert kind == KIND_NORMAL_FEATURES
    np.testing.assert_array_equal(
        rows, np.concatenate([a.compiled_form()[1], b.compiled_form()[1]])
    )
    np.testing.assert_allclose(s(POINTS), a(POINTS) + b(POINTS), rtol=1e-15)
    with pytest.raises(ValueError, match="not a Density"):
        DensitySum([a, 1.0])  # type: ignore[list-item]


def test_engine_error_on_polygon_features_is_what_the_docstring_says():
    """The engine integrates polygon features by quadrature: against the exact moments, the
    fixed rule at subdivisions 8 on 32 agents (the module docstring's figures)."""
    polys = [
        np.array([[100, 100], [400, 120], [350, 380], [90, 300.0]]),
        np.array([[500, 500], [900, 520], [880, 900], [700, 700], [520, 880.0]]),
        np.array([[300, 250], [650, 260], [600, 600.0]]),
    ]
    u = UniformPolygons(polys, [1.0, 0.5, 2.0])
    Q = ConvexPolygon.box(0, 0, 1024, 1024)
    p = np.random.default_rng(0).uniform(0, 1024, (32, 2))
    part = partition(p, Q, u, tol=math.inf, subdivisions=8, compute_mec=False)
    ex = [u.moments(c, p[i]) for i, c in enumerate(part.cells)]
    mass = np.array([e[0] for e in ex])
    cost = np.array([e[2] for e in ex])
    assert mass.sum() == pytest.approx(u.mass(), rel=1e-12)  # the cells tile Q
    assert np.max(np.abs(part.mass - mass)) <= 1e-3 * mass.sum()
    assert abs(part.cost - cost.sum()) <= 3e-3 * cost.sum()


def test_env_runs_a_read_instance(tmp_path, make_env):

    rng = np.random.default_rng(3)
    write_idf(
        tmp_path / "0.env",
        DensitySum([NormalFeatureDraw()(rng), UniformPolygons([SQUARE], [1e-4])]),
    )
    write_positions(tmp_path / "0.pos", rng.uniform(0, 1024, (32, 2)))
    env = make_env(
        max_cycles=3,
        subdivisions=8,
        **read_instance(tmp_path / "0.env", tmp_path / "0.pos"),
    )
    env.reset(seed=0)
    for _ in range(2):
        _, _, _, _, infos = env.step({a: np.zeros(2, np.float32) for a in env.agents})
    assert np.isfinite(infos["agent_0"]["cost"])


def test_benchmark_without_coveragecontrol_prints_how_to_install(monkeypatch, capsys):
    import importlib.metadata

    from benchmarks import coveragecontrol as bench

    def missing(name):
        raise importlib.metadata.PackageNotFoundError(name)

    monkeypatch.setattr(importlib.metadata, "version", missing)
    assert bench.main([]) == 0
    out = capsys.readouterr().out
    assert "coverage_control is not installed" in out and "pip install" in out


# -- the knowledge baselines under CoverageControl's rules (baselines.knowledge) ------------


def test_cells_clipped_to_boxes_match_shapely():
    import shapely

    from baselines.knowledge import _clip_boxes

    rng = np.random.default_rng(0)
    polys, centers, halves = [], [], []
    for _ in range(60):
        hull = shapely.convex_hull(shapely.MultiPoint(rng.uniform(0, 10, (8, 2))))
        v = np.asarray(hull.exterior.coords)[:-1]
        polys.append(v if shapely.LinearRing(v).is_ccw else v[::-1])
        centers.append(rng.uniform(0, 10, 2))
        halves.append(3.0)
    off = np.concatenate([[0], np.cumsum([p.shape[0] for p in polys])])
    cv, co = _clip_boxes(np.concatenate(polys), off, np.array(centers), 3.0)
    for i, (p, c) in enumerate(zip(polys, centers)):
        got = cv[co[i] : co[i + 1]]
        ref = shapely.Polygon(p).intersection(shapely.box(*(c - 3.0), *(c + 3.0)))
        assert (shapely.Polygon(got).area if got.shape[0] >= 3 else 0.0) == pytest.approx(
            ref.area, abs=1e-9
        )


def _knowledge_env():
    from coverage_env import voronoi_coverage_v0

    # one feature far from two agents: nothing is sensed in their cells at the start
    nf = NormalFeatures([[900.0, 900.0]], [40.0], [8.0])
    pos = np.array([[100.0, 100.0], [300.0, 120.0]])
    env = voronoi_coverage_v0.parallel_env(
        scenario="lpac", n_agents=2, density=nf, initial_positions=pos, max_cycles=5
    )
    env.reset(seed=0)
    return env


@pytest.mark.parametrize("name", ["centralized_cvt", "decentralized_cvt"])
def test_an_empty_believed_cell_sends_the_agent_to_its_vertex_mean(name):
    from baselines import make_controller

    env = _knowledge_env()
    moved = make_controller(name)
    moved.bind(env)
    views = env.agent_views()
    act = moved.act(views)["agent_0"]
    if name == "centralized_cvt":  # the exact cell's vertex mean
        part = env.partition
        goal = part.vertices[part.offsets[0] : part.offsets[1]].mean(axis=0)
        step = goal - views["agent_0"].position
        assert np.dot(act, step) / (np.linalg.norm(act) * np.linalg.norm(step)) > 0.999
    assert np.linalg.norm(act) > 0.1
    stay = make_controller(name, empty_cell="stay")
    stay.bind(env)
    assert np.all(stay.act(env.agent_views())["agent_0"] == 0.0)
    with pytest.raises(ValueError, match="empty_cell"):
        make_controller(name, empty_cell="centre")


def test_decentralized_window_is_checked_and_clips_the_cell():
    from baselines import make_controller

    env = _knowledge_env()
    views = env.agent_views()
    goals = {}
    for w in (None, 100.0, math.inf):
        c = make_controller("decentralized_cvt", window=w)
        c.bind(env)
        goals[w] = c.act(views)["agent_0"]
    # a window of side 100 about (100, 100) holds [50, 150]^2: a short step; no window: far
    assert (
        np.linalg.norm(goals[100.0])
        < np.linalg.norm(goals[None])
        <= np.linalg.norm(goals[math.inf]) + 1e-6
    )
    with pytest.raises(ValueError, match="window"):
        make_controller("decentralized_cvt", window=-1.0)
