"""Tests of `stljax.language.regions`: constructors, degenerate inputs, geometry, induced
formulas."""

from __future__ import annotations

import doctest
import itertools

import numpy as np
import pytest
from helpers import examples
from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st

import stljax.language.regions
from stljax.errors import RegionError
from stljax.language.formula import And
from stljax.language.formula import Not
from stljax.language.formula import Predicate
from stljax.language.regions import Polytope
from stljax.language.regions import inside
from stljax.language.regions import outside

UNIT = Polytope.from_box([0.0, 0.0], [1.0, 1.0], name="unit")


def _as_set(region: Polytope) -> set[tuple]:
    """Faces as a set of rounded (normal, offset) pairs: equal regions, any face order."""
    return {
        (tuple(np.round(g, 12) + 0.0), round(off, 12) + 0.0)
        for g, off in zip(region.normals, region.offsets, strict=True)
    }


# ---------------------------------------------------------------------------------------------
# Constructors


def test_from_box():
    box = Polytope.from_box([-1.0, 0.5], [2.0, 1.5], name="b")
    assert box.dim == 2 and box.n_faces == 4
    assert _as_set(box) == {
        ((1.0, 0.0), 2.0), ((0.0, 1.0), 1.5), ((-1.0, 0.0), 1.0), ((0.0, -1.0), -0.5)
    }
    assert box.name == "b"
    assert Polytope.from_box([0.0], [2.0]).dim == 1


def test_storage_is_plain_python_floats_without_negative_zero():
    box = Polytope.from_box([0.0, 0.0], [1.0, 1.0])
    assert all(type(v) is float for v in box.offsets)
    assert all(type(v) is float for row in box.normals for v in row)
    assert all(str(v) != "-0.0" for v in (*box.offsets, *itertools.chain(*box.normals)))
    made = Polytope(np.array([[1.0, 0.0], [-1.0, 0.0]]), np.array([1.0, 0.0]))
    assert made.normals == ((1.0, 0.0), (-1.0, 0.0))
    assert hash(made) == hash(Polytope(((1.0, 0.0), (-1.0, 0.0)), (1.0, 0.0)))


@pytest.mark.parametrize(
    ("lower", "upper", "pattern"),
    [
        ([0.0, 1.0], [1.0, 1.0], r"box 'b' is empty or flat in dimension 1: lower 1.0 >= upper"),
        ([2.0], [1.0], r"box 'b' is empty or flat in dimension 0"),
        ([0.0, 0.0], [1.0], r"box bounds must be equal-length vectors"),
        ([], [], r"box bounds must be equal-length vectors"),
        ([0.0, np.nan], [1.0, 1.0], r"box 'b' has NaN or infinite bounds"),
        ([0.0, -np.inf], [1.0, 1.0], r"box 'b' has NaN or infinite bounds"),
    ],
)
def test_from_box_rejects_bad_bounds(lower, upper, pattern):
    with pytest.raises(RegionError, match=pattern):
        Polytope.from_box(lower, upper, name="b")


def test_from_halfspaces_normalises_rows():
    region = Polytope.from_halfspaces([[2.0, 0.0], [0.0, -4.0], [3.0, 4.0]], [2.0, 4.0, 10.0])
    np.testing.assert_allclose(np.linalg.norm(region.G, axis=1), 1.0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(region.G, [[1.0, 0.0], [0.0, -1.0], [0.6, 0.8]], atol=1e-15)
    np.testing.assert_allclose(region.l, [1.0, 1.0, 2.0], atol=1e-15)
    # Scaling a row does not change the region.
    same = Polytope.from_halfspaces([[1.0, 0.0], [0.0, -1.0], [0.3, 0.4]], [1.0, 1.0, 1.0])
    assert same == region


@pytest.mark.parametrize(
    ("G", "l", "pattern"),
    [
        ([[1.0, 0.0], [0.0, 0.0]], [1.0, 1.0], r"region 'h': row 1 of G is zero"),
        ([[1.0, 0.0]], [1.0, 2.0], r"G must be \(f, n\) and l \(f,\), got \(1, 2\) and \(2,\)"),
        ([1.0, 0.0], [1.0], r"G must be \(f, n\)"),
        ([[np.nan, 1.0]], [1.0], r"region 'h' has NaN or infinite coefficients"),
        ([[1.0, 1.0]], [np.inf], r"region 'h' has NaN or infinite coefficients"),
    ],
)
def test_from_halfspaces_rejects_bad_input(G, l, pattern):  # noqa: E741
    with pytest.raises(RegionError, match=pattern):
        Polytope.from_halfspaces(G, l, name="h")


@pytest.mark.parametrize(
    ("normals", "offsets", "pattern"),
    [
        (((2.0, 0.0),), (1.0,), r"rows of G must have unit norm .*got norms \[2.\]"),
        ((), (), r"normals must be a non-empty \(faces, dims\) array"),
        (((1.0, 0.0),), (1.0, 2.0), r"offsets must have shape \(1,\), got \(2,\)"),
        (((1.0, 0.0),), (np.nan,), r"region \(unnamed\) has NaN or infinite coefficients"),
    ],
)
def test_direct_construction_checks_invariants(normals, offsets, pattern):
    with pytest.raises(RegionError, match=pattern):
        Polytope(normals, offsets)


def test_from_vertices_is_the_hull_of_unordered_points():
    # Corners in any order, plus interior points and duplicates: the hull is the unit square.
    points = [[1, 1], [0, 0], [0.5, 0.5], [1, 0], [0.2, 0.7], [0, 1], [0, 0], [1, 1], [0.5, 0]]
    region = Polytope.from_vertices(points, name="sq")
    assert region.n_faces == 4  # interior points and the edge midpoint give no face
    assert _as_set(region) == _as_set(UNIT)
    assert region.name == "sq"


def test_from_vertices_of_a_triangle_and_a_3d_cube():
    tri = Polytope.from_vertices([[0, 0], [2, 0], [0, 2]])
    assert tri.n_faces == 3
    assert tri.contains([0.5, 0.5]) and not tri.contains([1.5, 1.5])
    cube = Polytope.from_vertices(list(itertools.product([0.0, 1.0], repeat=3)))
    assert cube.n_faces == 6  # Qhull's triangulated facets are merged per plane
    assert _as_set(cube) == _as_set(Polytope.from_box([0, 0, 0], [1, 1, 1]))


def test_from_vertices_in_1d_is_an_interval():
    assert Polytope.from_vertices([[0.5], [-1.0], [0.0]]) == Polytope.from_box([-1.0], [0.5])


def test_from_coordinate_lists_matches_from_vertices():
    xs, ys = [0.1, 0.3, 0.3, 0.1], [0.2, 0.2, 0.4, 0.4]
    region = Polytope.from_coordinate_lists(xs, ys, name="goal")
    assert region == Polytope.from_vertices(list(zip(xs, ys, strict=True)))
    assert _as_set(region) == _as_set(Polytope.from_box([0.1, 0.2], [0.3, 0.4]))
    # Unordered lists give the same hull.
    assert _as_set(Polytope.from_coordinate_lists([0.3, 0.1, 0.1, 0.3], [0.4, 0.2, 0.4, 0.2])) == (
        _as_set(region)
    )


@pytest.mark.parametrize(
    ("points", "pattern"),
    [
        ([[0, 0], [1, 1]], r"region 'r': needs at least 3 distinct points in 2D, got 2"),
        ([[0, 0], [1, 1], [0, 0], [1, 1]], r"needs at least 3 distinct points in 2D, got 2"),
        ([[0, 0], [1, 1], [2, 2], [3, 3]], r"region 'r': points are collinear/coplanar"),
        ([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], r"collinear/coplanar \(zero volume\)"),
        ([[0, 0], [1, np.nan], [0, 1]], r"region 'r': vertices contain NaN or inf"),
        ([[0, 0], [1, np.inf], [0, 1]], r"vertices contain NaN or inf"),
        ([[1.0], [1.0]], r"region 'r': needs 2 distinct points in 1D"),
        ([1.0, 2.0, 3.0], r"vertices must be an \(m, n\) array of points, got shape \(3,\)"),
    ],
)
def test_degenerate_vertices(points, pattern):
    with pytest.raises(RegionError, match=pattern):
        Polytope.from_vertices(points, name="r")


def test_degenerate_coordinate_lists():
    with pytest.raises(RegionError, match=r"xs and ys must be lists of equal length, got \(3,\) "
                       r"and \(2,\)"):
        Polytope.from_coordinate_lists([0, 1, 0], [0, 1])
    with pytest.raises(RegionError, match=r"region \(unnamed\): points are collinear"):
        Polytope.from_coordinate_lists([0, 1, 2], [0, 1, 2])


# ---------------------------------------------------------------------------------------------
# Geometry


def test_contains():
    assert UNIT.contains([0.5, 0.5]) is True
    assert UNIT.contains([1.0, 1.0]) is True  # closed set
    assert UNIT.contains([1.5, 0.5]) is False
    np.testing.assert_array_equal(
        UNIT.contains(np.array([[[0.5, 0.5], [2.0, 0.0]]])), [[True, False]]
    )


def test_signed_distance_of_a_box():
    points = np.array([[0.5, 0.2], [0.5, 0.5], [2.0, 0.5], [0.5, -0.25], [1.0, 0.3]])
    np.testing.assert_allclose(UNIT.signed_distance(points), [0.2, 0.5, -1.0, -0.25, 0.0])
    assert UNIT.signed_distance(np.zeros((3, 0, 2))).shape == (3, 0)


def test_signed_distance_is_the_euclidean_distance_to_the_faces():
    # A rotated square (diamond) |x| + |y| <= 1: each face is at distance 1/sqrt(2) from 0.
    diamond = Polytope.from_vertices([[1, 0], [0, 1], [-1, 0], [0, -1]])
    assert diamond.signed_distance([0.0, 0.0]) == pytest.approx(1 / np.sqrt(2))
    # (2, 2) is at Euclidean distance 3/sqrt(2) from the line x + y = 1.
    assert diamond.signed_distance([2.0, 2.0]) == pytest.approx(-3 / np.sqrt(2))
    # Scaling the inequalities of from_halfspaces does not change distances.
    scaled = Polytope.from_halfspaces([[5.0, 5.0], [-7.0, 7.0], [-1.0, -1.0], [2.0, -2.0]],
                                      [5.0, 7.0, 1.0, 2.0])
    assert scaled.signed_distance([0.25, 0.0]) == pytest.approx(0.75 / np.sqrt(2))


@settings(max_examples=examples(50), deadline=None)
@given(
    st.floats(-3, 3, allow_nan=False),
    st.floats(-3, 3, allow_nan=False),
)
def test_signed_distance_inside_a_box_is_the_distance_to_the_nearest_face(px, py):
    lo, hi = np.array([-1.0, -0.5]), np.array([2.0, 1.0])
    box = Polytope.from_box(lo, hi)
    point = np.array([px, py])
    expected = min(*(point - lo), *(hi - point))
    assert box.signed_distance(point) == pytest.approx(expected, abs=1e-12)
    assert box.contains(point) == (expected >= 0)


def test_shrink_and_grow():
    shrunk = UNIT.shrink(0.1)
    assert _as_set(shrunk) == _as_set(Polytope.from_box([0.1, 0.1], [0.9, 0.9]))
    assert shrunk.name == "unit"
    assert UNIT.grow(0.5) == UNIT.shrink(-0.5)
    assert _as_set(UNIT.grow(0.5)) == _as_set(Polytope.from_box([-0.5, -0.5], [1.5, 1.5]))
    assert shrunk.signed_distance([0.5, 0.5]) == pytest.approx(
        UNIT.signed_distance([0.5, 0.5]) - 0.1
    )
    with pytest.raises(RegionError, match=r"margin must be finite, got nan"):
        UNIT.shrink(float("nan"))
    with pytest.raises(RegionError, match=r"margin must be finite, got inf"):
        UNIT.grow(float("-inf"))


def test_chebyshev_radius_and_emptiness():
    assert UNIT.chebyshev_radius() == pytest.approx(0.5)
    centre, radius = UNIT.chebyshev()
    np.testing.assert_allclose(centre, [0.5, 0.5], atol=1e-9)
    tri = Polytope.from_vertices([[0, 0], [2, 0], [0, 2]])
    assert tri.chebyshev_radius() == pytest.approx(2 - np.sqrt(2))
    assert not UNIT.is_empty()
    assert not UNIT.shrink(0.49).is_empty()
    assert UNIT.shrink(0.6).chebyshev_radius() == pytest.approx(-0.1)
    assert UNIT.shrink(0.6).is_empty()


@pytest.mark.parametrize("corner", [0.0, 0.1, 0.3, -0.7, 0.55])
def test_shrinking_a_04_m_box_by_02_m_is_empty(corner):
    box = Polytope.from_box([corner, corner], [corner + 0.4, corner + 0.4])
    assert not box.shrink(0.19).is_empty()
    assert box.shrink(0.2).is_empty()  # a single point: no interior
    assert box.shrink(0.21).is_empty()


def test_unbounded_region_has_a_capped_radius():
    halfplane = Polytope.from_halfspaces([[1.0, 0.0]], [1.0])
    assert halfplane.chebyshev_radius() == pytest.approx(1e6)
    assert not halfplane.is_empty()


def test_vertices_are_counter_clockwise():
    points = [[0.3, 0.1], [0.0, 0.0], [0.5, 0.6], [0.1, 0.5], [0.2, 0.2]]  # (0.2, 0.2) inside
    region = Polytope.from_vertices(points)
    vertices = region.vertices()
    assert len(vertices) == 4
    assert {tuple(np.round(v, 12) + 0.0) for v in vertices} == {
        (0.3, 0.1), (0.0, 0.0), (0.5, 0.6), (0.1, 0.5)
    }
    # Counter-clockwise: positive signed area (shoelace) and every turn is a left turn.
    x, y = vertices[:, 0], vertices[:, 1]
    assert 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) > 0
    edges = np.roll(vertices, -1, axis=0) - vertices
    turns = edges[:, 0] * np.roll(edges[:, 1], -1) - edges[:, 1] * np.roll(edges[:, 0], -1)
    assert np.all(turns > 0)
    np.testing.assert_allclose(UNIT.vertices(), [[0, 0], [1, 0], [1, 1], [0, 1]], atol=1e-12)


def test_vertices_errors():
    with pytest.raises(RegionError, match=r"vertices\(\) is for 2D regions, this one is 1D"):
        Polytope.from_box([0.0], [1.0]).vertices()
    with pytest.raises(RegionError, match=r"region 'unit' is empty or flat"):
        UNIT.shrink(0.6).vertices()
    with pytest.raises(RegionError, match=r"region \(unnamed\) is unbounded"):
        Polytope.from_halfspaces([[1.0, 0.0], [0.0, 1.0]], [1.0, 1.0]).vertices()


# ---------------------------------------------------------------------------------------------
# Formulas


def test_inside_is_the_conjunction_of_the_face_predicates():
    phi = UNIT.inside((2, 3))
    assert isinstance(phi, And)
    assert set(phi.operands) == {
        Predicate((2,), (-1.0,), -1.0),  # 1 - x >= 0
        Predicate((3,), (-1.0,), -1.0),
        Predicate((2,), (1.0,), 0.0),  # x - 0 >= 0
        Predicate((3,), (1.0,), 0.0),
    }
    assert [p.name for p in phi.operands] == [f"unit[{i}]" for i in range(4)]
    assert inside(UNIT, (2, 3)) == phi


def test_face_predicate_robustness_is_the_face_distance():
    region = Polytope.from_vertices([[1, 0], [0, 1], [-1, 0], [0, -1]])
    point = np.array([0.2, -0.1])
    values = [
        sum(c * point[ch] for ch, c in zip(p.channels, p.coefficients, strict=True)) - p.bound
        for p in region.face_predicates((0, 1))
    ]
    assert min(values) == pytest.approx(region.signed_distance(point))
    np.testing.assert_allclose(sorted(values), sorted(region.l - region.G @ point))


def test_face_predicates_drop_zero_coefficients():
    for pred in UNIT.face_predicates((0, 5)):
        assert len(pred.channels) == 1


def test_outside_is_the_negation_of_inside():
    assert UNIT.outside((0, 1)) == Not(UNIT.inside((0, 1)))
    assert outside(UNIT, (0, 1)) == Not(UNIT.inside((0, 1)))


def test_a_single_face_gives_a_single_predicate():
    halfplane = Polytope.from_halfspaces([[0.0, 2.0]], [1.0])
    assert halfplane.inside((0, 1)) == Predicate((1,), (-1.0,), -0.5)


def test_inside_checks_the_channel_count():
    with pytest.raises(RegionError, match=r"region 'unit' is 2D but 3 channels were given"):
        UNIT.inside((0, 1, 2))
    with pytest.raises(RegionError, match=r"is 2D but 1 channels were given"):
        UNIT.outside((0,))


def test_equality_ignores_the_name():
    assert Polytope.from_box([0, 0], [1, 1], name="a") == Polytope.from_box([0, 0], [1, 1])
    assert len({Polytope.from_box([0, 0], [1, 1], name="a"), UNIT}) == 1


def test_doctests_of_the_regions_module():
    result = doctest.testmod(stljax.language.regions)
    assert result.failed == 0 and result.attempted > 0
