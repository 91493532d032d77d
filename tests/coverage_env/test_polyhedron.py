import pickle

import numpy as np
import pytest

from coverage_env import ConvexPolyhedron


def _random_polyhedron(rng: np.random.Generator, k: int = 20) -> ConvexPolyhedron:
    return ConvexPolyhedron(rng.normal(size=(k, 3)) * rng.uniform(0.5, 2.0, 3))


def test_box__closed_forms():
    Q = ConvexPolyhedron.box((0, 0, 0), (1, 2, 3))
    assert Q.volume == pytest.approx(6.0, rel=1e-15)
    np.testing.assert_allclose(Q.centroid, [0.5, 1.0, 1.5], atol=1e-15)
    # int ||q - c||^2 over a box a x b x c: V (a^2 + b^2 + c^2) / 12
    assert Q.polar_moment == pytest.approx(6.0 * 14.0 / 12.0, rel=1e-14)
    assert Q.diameter == pytest.approx(np.sqrt(14.0), rel=1e-15)
    assert Q.bounds == (0.0, 0.0, 0.0, 1.0, 2.0, 3.0)
    assert (Q.n_vertices, Q.n_faces, Q.edges.shape[0]) == (8, 6, 12)


@pytest.mark.parametrize(
    "kind, counts, volume",
    [
        ("tetrahedron", (4, 4, 6), 8.0 / (9.0 * np.sqrt(3.0))),
        ("cube", (8, 6, 12), (2.0 / np.sqrt(3.0)) ** 3),
        ("octahedron", (6, 8, 12), 4.0 / 3.0),
        ("icosahedron", (12, 20, 30), 5 * (3 + np.sqrt(5)) / 12 / np.sin(2 * np.pi / 5) ** 3),
        (
            "dodecahedron",
            (20, 12, 30),
            (15 + 7 * np.sqrt(5)) / 4 * (4 / (np.sqrt(3) * (1 + np.sqrt(5)))) ** 3,
        ),
    ],
)
def test_regular_solids(kind, counts, volume):
    Q = ConvexPolyhedron.regular(kind, radius=2.0, center=(1.0, -2.0, 3.0))
    assert (Q.n_vertices, Q.n_faces, Q.edges.shape[0]) == counts
    assert Q.volume == pytest.approx(8.0 * volume, rel=1e-13)
    np.testing.assert_allclose(Q.centroid, [1.0, -2.0, 3.0], atol=1e-14)
    np.testing.assert_allclose(np.linalg.norm(Q.vertices - Q.centroid, axis=1), 2.0, rtol=1e-14)


def test_named_solids():
    assert ConvexPolyhedron.tetrahedron().n_faces == 4
    assert ConvexPolyhedron.octahedron().n_faces == 8
    assert ConvexPolyhedron.unit_cube() == ConvexPolyhedron.box((0, 0, 0), (1, 1, 1))


def test_faces_are_ccw_seen_from_outside_and_hold_their_plane():
    rng = np.random.default_rng(0)
    for Q in (_random_polyhedron(rng), ConvexPolyhedron.regular("dodecahedron")):
        for f, n, b in zip(Q.faces, Q.face_normals, Q.face_offsets):
            v = Q.vertices[f]
            np.testing.assert_allclose(v @ n, b, atol=1e-12)
            area_vec = sum(np.cross(v[k] - v[0], v[k + 1] - v[0]) for k in range(1, len(f) - 1))
            assert area_vec @ n > 0
        assert np.all(Q.face_normals @ Q.centroid < Q.face_offsets)


def test_interior_and_non_corner_points_are_dropped():
    cube = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], float)
    extra = [[0.5, 0.5, 0.5], [0.5, 0.5, 0.0], [0.5, 0.0, 0.0], [0.2, 0.3, 1.0]]
    Q = ConvexPolyhedron(np.vstack([cube, extra]))
    assert Q.n_vertices == 8 and Q.n_faces == 6
    assert Q.volume == pytest.approx(1.0, rel=1e-15)


@pytest.mark.parametrize(
    "vertices, message",
    [
        ([[0, 0, 0], [1, 0, 0], [0, 1, 0]], "at least 4"),
        ([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], "zero volume"),
        ([[0, 0, 0], [1, 0, 0], [0, 1, 0], [np.nan, 0, 1]], "vertex 3 is not finite"),
        ([[0, 0], [1, 0], [0, 1], [1, 1]], "shape"),
        ([[1, 1, 1]] * 5, "coincide"),
        ([["a", "b", "c"]] * 4, "real numbers"),
    ],
)
def test_bad_vertices(vertices, message):
    with pytest.raises(ValueError, match=message):
        ConvexPolyhedron(vertices)


def test_bad_box_and_solid_arguments():
    with pytest.raises(ValueError, match="hi > lo"):
        ConvexPolyhedron.box((0, 0, 0), (1, 0, 1))
    with pytest.raises(ValueError, match="lo must be three"):
        ConvexPolyhedron.box((0, 0), (1, 1, 1))
    with pytest.raises(ValueError, match="kind must be one of"):
        ConvexPolyhedron.regular("sphere")
    with pytest.raises(ValueError, match="radius must be positive"):
        ConvexPolyhedron.regular("cube", radius=-1.0)
    with pytest.raises(ValueError, match="center must be three"):
        ConvexPolyhedron.regular("cube", center=(0, np.inf, 0))


def test_from_halfspaces__box_and_errors():
    A = np.vstack([np.eye(3), -np.eye(3)]) * 3.0
    Q = ConvexPolyhedron.from_halfspaces(A, 3.0 * np.array([1, 2, 3, 0, 0, 0]))
    assert Q.volume == pytest.approx(6.0, rel=1e-12)
    np.testing.assert_allclose(Q.centroid, [0.5, 1.0, 1.5], atol=1e-12)
    with pytest.raises(ValueError, match="do not bound"):
        ConvexPolyhedron.from_halfspaces(A[:5], [1, 1, 1, 0, 0])
    with pytest.raises(ValueError, match="no common point|no volume"):
        ConvexPolyhedron.from_halfspaces(A, [-1, 1, 1, 0, 0, 0])
    with pytest.raises(ValueError, match="no volume"):
        ConvexPolyhedron.from_halfspaces(A, [0, 1, 1, 0, 0, 0])
    with pytest.raises(ValueError, match=r"A\[2\] is zero"):
        ConvexPolyhedron.from_halfspaces(np.vstack([A[:2], [[0, 0, 0]], A[3:]]), np.ones(6))
    with pytest.raises(ValueError, match="half-space 1 is not finite"):
        ConvexPolyhedron.from_halfspaces(A, [1, np.nan, 1, 0, 0, 0])
    with pytest.raises(ValueError, match="b must have shape"):
        ConvexPolyhedron.from_halfspaces(A, [1, 1])


def test_from_halfspaces__matches_hull_of_random_polyhedron():
    rng = np.random.default_rng(1)
    Q = _random_polyhedron(rng)
    R = ConvexPolyhedron.from_halfspaces(Q.face_normals, Q.face_offsets)
    assert R.volume == pytest.approx(Q.volume, rel=1e-12)
    np.testing.assert_allclose(R.centroid, Q.centroid, atol=1e-12 * Q.diameter)
    assert R.n_faces == Q.n_faces


@pytest.mark.parametrize("offset, scale", [(1e6, 1.0), (1e7, 1e-3), (-3e4, 1e3), (0.0, 1e-20)])
def test_exact_at_any_offset_and_scale(offset, scale):
    rng = np.random.default_rng(2)
    shift = np.array([offset, -0.5 * offset, 2.0 * offset])
    v = rng.normal(size=(30, 3)) * scale + shift
    Q = ConvexPolyhedron(v)
    Q0 = ConvexPolyhedron((v - shift) / scale)  # the same corners (v - shift is exact)
    assert Q.volume == pytest.approx(Q0.volume * scale**3, rel=1e-12)
    assert Q.polar_moment == pytest.approx(Q0.polar_moment * scale**5, rel=1e-12)
    assert Q.diameter == pytest.approx(Q0.diameter * scale, rel=1e-13)
    ulp = 4 * np.finfo(float).eps * np.abs(shift).max() / scale  # of coordinates near shift
    np.testing.assert_allclose((Q.centroid - shift) / scale, Q0.centroid, atol=1e-12 + ulp)
    x = rng.normal(size=(200, 3)) * 3
    np.testing.assert_array_equal(Q.contains(x * scale + shift), Q0.contains(x))
    pr = (Q.project(x * scale + shift) - shift) / scale
    np.testing.assert_allclose(pr, Q0.project(x), atol=1e-12 + 2 * ulp)


def test_project__is_the_nearest_point():
    rng = np.random.default_rng(3)
    for Q in (_random_polyhedron(rng, 12), ConvexPolyhedron.regular("icosahedron")):
        x = rng.normal(size=(500, 3)) * 3
        pr = Q.project(x)
        assert Q.contains(pr).all()
        inside = Q.contains(x, tol=0.0)
        np.testing.assert_array_equal(pr[inside], x[inside])
        # the variational inequality of the nearest point: (x - pr) . (v - pr) <= 0 for all v
        viol = np.einsum("mj,mkj->mk", x - pr, Q.vertices[None] - pr[:, None])
        assert viol.max() <= 1e-12 * Q.diameter**2
        # no sampled point of Q is nearer
        s = Q.sample_uniform(rng, 2000)
        d = np.linalg.norm(x - pr, axis=1)
        dmin = np.min(np.linalg.norm(x[:, None] - s[None], axis=2), axis=1)
        assert np.all(d <= dmin + 1e-12)


def test_project__box_is_clipping_and_far_points():
    Q = ConvexPolyhedron.box((0, 0, 0), (1, 2, 3))
    x = np.random.default_rng(4).normal(size=(300, 3)) * 5
    np.testing.assert_allclose(Q.project(x), np.clip(x, 0, [1, 2, 3]), atol=1e-15)
    far = np.array([[1e300, -1e300, 1.0]])
    np.testing.assert_allclose(Q.project(far), [[1.0, 0.0, 1.0]])
    with pytest.raises(ValueError, match=r"points\[1\] is not finite"):
        Q.project([[0, 0, 0], [np.nan, 0, 0]])


def test_sample_uniform():
    Q = ConvexPolyhedron.regular("octahedron", 2.0, (5.0, 0.0, -1.0))
    s = Q.sample_uniform(np.random.default_rng(5), 40000)
    assert s.shape == (40000, 3) and Q.contains(s).all()
    np.testing.assert_allclose(s.mean(axis=0), Q.centroid, atol=0.03)
    # second moment: int ||q - c||^2 / V
    assert np.mean(np.sum((s - Q.centroid) ** 2, axis=1)) == pytest.approx(
        Q.polar_moment / Q.volume, rel=0.02
    )
    a = Q.sample_uniform(np.random.default_rng(6), 10)
    b = Q.sample_uniform(10, np.random.default_rng(6))
    np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="Generator"):
        Q.sample_uniform(3, 4)
    with pytest.raises(ValueError, match="non-negative integer"):
        Q.sample_uniform(np.random.default_rng(0), -1)


def test_validate_points_and_contains():
    Q = ConvexPolyhedron.unit_cube()
    assert Q.contains([[0.5, 0.5, 0.5], [1.0, 1.0, 1.0], [1.1, 0.5, 0.5]]).tolist() == [
        True,
        True,
        False,
    ]
    assert not Q.contains([[np.nan, 0.5, 0.5]])[0]
    with pytest.raises(ValueError, match=r"points\[1\] = .* lies outside"):
        Q.validate_points([[0.5, 0.5, 0.5], [2.0, 0.5, 0.5]])
    with pytest.raises(ValueError, match=r"shape \(m, 3\)"):
        Q.validate_points([[0.5, 0.5]])
    np.testing.assert_allclose(Q.signed_distance([[0.5, 0.5, 0.5]]), [-0.5])


def test_pickle_eq_hash_repr():
    Q = ConvexPolyhedron.regular("icosahedron")
    R = pickle.loads(pickle.dumps(Q))
    assert R == Q and hash(R) == hash(Q) and R.volume == Q.volume
    assert repr(Q).startswith("ConvexPolyhedron([[")
    assert Q != ConvexPolyhedron.unit_cube()
    with pytest.raises(ValueError):
        Q.vertices[0, 0] = 1.0
